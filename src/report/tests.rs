use super::*;
use crate::journal::FieldVerdict;

fn alarm(id: &str, tss: u8, route_m: f64, km: Option<f64>) -> Alarm {
    Alarm {
        time_utc: "2026-01-01T00:00:19.993Z".into(),
        lon: 121.4 + route_m * 1e-5,
        position_sigma_m: 0.3,
        route_chainage_m: Some(route_m),
        route_rail: Some(Rail::Right),
        line: Some("M2 <east>".into()),
        track: Some("1".into()),
        km,
        revision: 1,
        speed_mps: 15.0,
        tss,
        class: crate::TRACK_SERVICE_STATES[tss as usize - 1].into(),
        ..Alarm::for_test(id, route_m - 100.0)
    }
}

fn stretch(from_m: f64, to_m: f64, state: Inspection) -> Stretch {
    Stretch {
        id: format!("c:{from_m}"),
        time_s: 0.0,
        rail: Rail::Left,
        from_m,
        to_m,
        state,
        route_from_m: Some(from_m + 100.0),
        route_to_m: Some(to_m + 100.0),
        route_rail: Some(Rail::Right),
        km_from: Some(12.6 + from_m / 1000.0),
        km_to: Some(12.6 + to_m / 1000.0),
        line: None,
        track: None,
    }
}

#[test]
fn every_alarm_is_a_row_and_text_is_escaped() {
    let alarms = [
        alarm("a<1>", 4, 1200.0, Some(13.7)),
        alarm("b", 7, 1500.0, Some(14.0)),
    ];
    let coverage = [
        stretch(0.0, 1000.0, Inspection::Inspected),
        stretch(1000.0, 1040.0, Inspection::TooSlow),
    ];
    let verdicts = HashMap::from([(
        "b".to_string(),
        Ack {
            alarm_id: "b".into(),
            verdict: FieldVerdict::Confirmed,
            note: None,
            time_utc: String::new(),
            time_s: 0.0,
        },
    )]);
    let route = Route::straight(
        GeoPoint {
            lat: 31.2,
            lon: 121.4,
        },
        90.0,
        3000.0,
    );
    let h = html(&ReportInput {
        title: "run & co",
        alarms: &alarms,
        vehicle: &[],
        coverage: &coverage,
        verdicts: &verdicts,
        route: Some(&route),
        health: &[],
        evidence: &HashMap::new(),
    });
    assert_eq!(h.matches("<tr data-class=").count(), 2);
    assert!(
        h.contains("a&lt;1&gt;") && !h.contains("a<1>"),
        "ids escaped"
    );
    assert!(h.contains("M2 &lt;east&gt; / 1") && h.contains("run &amp; co"));
    // Placed by the line's kilometres, on the rail named in the map's direction.
    assert!(h.contains("<td class=\"n\">13.7000</td>") && h.contains("<td>right</td>"));
    assert!(h.contains("<td>confirmed</td>"));
    // The stretch not inspected is drawn over the route and in the strip chart.
    assert!(h.contains("too slow 13.600–13.640"), "{h}");
    assert!(
        h.matches("right rail 1100.0–1140.0 m: too slow").count() == 1,
        "{h}"
    );
    // The totals: by the rail of travel in the heading, in the map's direction in the table.
    assert!(
        h.contains(
            "inspected: left 1.00 of 1.04 km (not: too slow 0.04 km); right 0.00 of 0.00 km"
        ),
        "{h}"
    );
    assert!(
        h.contains("right rail inspected</td><td class=\"n\">1.00 of 1.04 km"),
        "{h}"
    );
}

#[test]
fn without_a_map_alarms_are_placed_by_the_run() {
    let mut a = alarm("a", 2, 1200.0, None);
    a.route_chainage_m = None;
    a.route_rail = None;
    let h = html(&ReportInput {
        title: "t",
        alarms: &[a],
        vehicle: &[],
        coverage: &[],
        verdicts: &HashMap::new(),
        route: None,
        health: &[],
        evidence: &HashMap::new(),
    });
    assert!(h.contains("Strip chart by rail (along the run, km)"));
    assert!(
        h.contains("<td class=\"n\">1.1000</td>") && h.contains("<td>left</td>"),
        "{h}"
    );
}
