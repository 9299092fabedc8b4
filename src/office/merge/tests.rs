use super::*;

const DAY_S: f64 = 86_400.0;

fn place(rail: Rail) -> Place {
    Place {
        line: "L1".into(),
        track: "1".into(),
        rail,
    }
}

fn seen(train: &str, source: &str, t: f64, m: f64, sigma_m: f64, tss: u8) -> Sighting {
    Sighting {
        train: train.into(),
        id: format!("{source}:L:{m:.3}:{t:.6}"),
        source: source.into(),
        time_s: t,
        place: place(Rail::Left),
        route_m: m,
        route_extent_m: None,
        sigma_m,
        tss,
        confidence: 0.9,
        severity_db: None,
        lat: 52.0,
        lon: 4.0 + m * 1e-5,
    }
}

/// A run's stretch of the left rail, closed at `t`.
fn pass(train: &str, source: &str, t: f64, from_m: f64, to_m: f64, inspected: bool) -> Covered {
    Covered {
        train: train.into(),
        id: format!("{source}:coverage:L:{from_m:.0}"),
        source: source.into(),
        time_s: t,
        place: place(Rail::Left),
        route_m: (from_m, to_m),
        inspected,
    }
}

#[test]
fn two_passes_seeing_one_place_confirm_one_defect_where_the_sharper_one_puts_it() {
    let s = [
        seen("t1", "a", 100.0, 500.0, 0.5, 2),
        seen("t2", "b", 200.0, 501.0, 1.0, 2),
    ];
    let c = [
        pass("t1", "a", 110.0, 0.0, 1000.0, true),
        pass("t2", "b", 210.0, 0.0, 1000.0, true),
    ];
    let d = defects(&s, &c, &MergeRules::default());
    assert_eq!(d.len(), 1, "{d:#?}");
    let d = &d[0];
    assert_eq!(d.state, DefectState::Confirmed);
    assert_eq!((d.passes_seen, d.passes_covered), (2, 2));
    // Weights 4 and 1: (4 × 500 + 501) / 5.
    assert!(
        (d.route_chainage_m - 500.2).abs() < 1e-9,
        "{}",
        d.route_chainage_m
    );
    assert!((d.sigma_m - (1.0f64 / 5.0).sqrt()).abs() < 1e-9);
    assert_eq!((d.tss, d.class.as_str()), (2, "local squats"));
    assert_eq!(d.first_seen_s, 100.0);
    assert_eq!(d.last_seen_s, 200.0);
}

#[test]
fn sightings_far_apart_for_their_sigma_or_on_another_rail_are_other_defects() {
    let mut other_rail = seen("t2", "b", 200.0, 500.0, 0.5, 2);
    other_rail.place = place(Rail::Right);
    let s = [
        seen("t1", "a", 100.0, 500.0, 0.5, 2),
        // 3 × √(0.5² + 0.5²) = 2.12 m: 2.5 m is another defect.
        seen("t2", "b", 200.0, 502.5, 0.5, 2),
        other_rail,
    ];
    let d = defects(&s, &[], &MergeRules::default());
    assert_eq!(d.len(), 3, "{d:#?}");
    assert!(d.iter().all(|d| d.state == DefectState::Suspected));
    // 2.0 m is within.
    let s = [
        seen("t1", "a", 100.0, 500.0, 0.5, 2),
        seen("t2", "b", 200.0, 502.0, 0.5, 2),
    ];
    assert_eq!(defects(&s, &[], &MergeRules::default()).len(), 1);
}

#[test]
fn a_sighting_once_and_then_clean_covering_passes_is_cleared_but_not_by_passes_that_did_not_look() {
    let s = [seen("t1", "a", 100.0, 500.0, 0.5, 6)];
    let mut c = vec![pass("t1", "a", 110.0, 0.0, 1000.0, true)];
    let state = |c: &[Covered]| {
        let d = defects(&s, c, &MergeRules::default());
        assert_eq!(d.len(), 1);
        (d[0].state, d[0].passes_covered)
    };
    assert_eq!(state(&c), (DefectState::Suspected, 1));
    // Too slow there: not a look.
    c.push(pass("t2", "b", 200.0, 0.0, 1000.0, false));
    // Inspected, but elsewhere.
    c.push(pass("t2", "b", 210.0, 1000.0, 2000.0, true));
    c.push(pass("t1", "c", 300.0, 0.0, 1000.0, true));
    c.push(pass("t2", "d", 400.0, 0.0, 1000.0, true));
    assert_eq!(state(&c), (DefectState::Suspected, 3));
    c.push(pass("t2", "e", 500.0, 0.0, 1000.0, true));
    assert_eq!(state(&c), (DefectState::Cleared, 4));
}

#[test]
fn a_confirmed_defect_seen_again_after_clean_passes_is_not_cleared() {
    let s = [
        seen("t1", "a", 100.0, 500.0, 0.5, 2),
        seen("t1", "b", 200.0, 500.2, 0.5, 2),
        seen("t1", "f", 600.0, 500.1, 0.5, 2),
    ];
    let mut c: Vec<Covered> = ["a", "b", "c", "d", "e", "f"]
        .iter()
        .enumerate()
        .map(|(i, r)| pass("t1", r, 110.0 + 100.0 * i as f64, 0.0, 1000.0, true))
        .collect();
    let d = defects(&s, &c, &MergeRules::default());
    assert_eq!(
        (d[0].state, d[0].passes_seen, d[0].passes_covered),
        (DefectState::Confirmed, 3, 6)
    );
    // Repaired after f: three clean passes clear it.
    for (i, r) in ["g", "h", "i"].iter().enumerate() {
        c.push(pass("t1", r, 710.0 + 100.0 * i as f64, 0.0, 1000.0, true));
    }
    assert_eq!(
        defects(&s, &c, &MergeRules::default())[0].state,
        DefectState::Cleared
    );
}

#[test]
fn a_sighting_whose_coverage_never_came_is_a_pass_of_its_own() {
    let s = [
        seen("t1", "a", 100.0, 500.0, 0.5, 2),
        seen("t1", "b", 200.0, 500.0, 0.5, 2),
    ];
    let d = defects(
        &s,
        &[pass("t1", "a", 110.0, 0.0, 1000.0, true)],
        &MergeRules::default(),
    );
    assert_eq!(
        (d[0].state, d[0].passes_seen, d[0].passes_covered),
        (DefectState::Confirmed, 2, 2)
    );
}

#[test]
fn one_run_out_and_back_is_two_passes_and_its_next_stretch_is_not_a_third() {
    // Out (stretches [0, 1000) and [1000, 2000)), back over the same rail.
    let s = [
        seen("t1", "a", 100.0, 999.8, 0.5, 2),
        seen("t1", "a", 400.0, 1000.6, 0.5, 2),
    ];
    let c = [
        pass("t1", "a", 110.0, 0.0, 1000.0, true),
        pass("t1", "a", 160.0, 1000.0, 2000.0, true),
        pass("t1", "a", 410.0, 500.0, 1500.0, true),
    ];
    let d = defects(&s, &c, &MergeRules::default());
    assert_eq!(d.len(), 1, "{d:#?}");
    assert!(d[0].route_chainage_m > 1000.0);
    assert_eq!((d[0].passes_seen, d[0].passes_covered), (2, 2), "{d:#?}");
    assert_eq!(d[0].state, DefectState::Confirmed);
}

#[test]
fn severity_by_pass_gives_the_growth_per_month_and_its_error() {
    let mut s: Vec<Sighting> = (0..4)
        .map(|i| {
            let mut x = seen(
                "t1",
                &format!("r{i}"),
                i as f64 * 30.0 * DAY_S,
                500.0,
                0.5,
                2,
            );
            x.severity_db = Some(10.0 + 2.0 * (i as f32) * (30.0 * DAY_S / MONTH_S) as f32);
            x
        })
        .collect();
    let d = defects(&s, &[], &MergeRules::default());
    assert_eq!(d[0].severity_by_pass.len(), 4);
    assert!(
        (d[0].growth_db_per_month.unwrap() - 2.0).abs() < 1e-3,
        "{d:#?}"
    );
    assert!(d[0].growth_sigma_db_per_month.unwrap() < 1e-3);
    // Noise gives an error; two passes a rate without one; passes a day apart no rate.
    s[1].severity_db = Some(13.0);
    let d = defects(&s, &[], &MergeRules::default());
    assert!(d[0].growth_sigma_db_per_month.unwrap() > 0.1, "{d:#?}");
    let d = defects(&s[..2], &[], &MergeRules::default());
    assert!(d[0].growth_db_per_month.is_some() && d[0].growth_sigma_db_per_month.is_none());
    s[1].time_s = DAY_S;
    assert_eq!(
        defects(&s[..2], &[], &MergeRules::default())[0].growth_db_per_month,
        None
    );
}

#[test]
fn the_class_is_the_one_most_passes_gave_and_extents_merge() {
    let mut s = vec![
        seen("t1", "a", 100.0, 500.0, 0.5, 4),
        seen("t1", "b", 200.0, 500.1, 0.5, 5),
        seen("t2", "c", 300.0, 500.2, 0.5, 5),
    ];
    assert_eq!(defects(&s, &[], &MergeRules::default())[0].tss, 5);
    for (x, e) in s
        .iter_mut()
        .zip([(480.0, 520.0), (525.0, 485.0), (490.0, 510.0)])
    {
        x.tss = 3;
        x.route_extent_m = Some(e);
    }
    s[0].route_m = 500.0;
    let d = defects(&s, &[], &MergeRules::default());
    assert_eq!(d.len(), 1);
    assert_eq!(
        (d[0].route_from_m, d[0].route_to_m),
        (Some(480.0), Some(525.0))
    );
}

#[test]
fn the_order_records_arrived_in_changes_nothing() {
    let s = vec![
        seen("t1", "a", 100.0, 500.0, 0.5, 2),
        seen("t2", "b", 200.0, 500.4, 0.7, 2),
        seen("t1", "c", 300.0, 800.0, 0.5, 6),
        seen("t2", "d", 400.0, 499.9, 0.6, 9),
    ];
    let c = vec![
        pass("t1", "a", 110.0, 0.0, 1000.0, true),
        pass("t2", "b", 210.0, 0.0, 1000.0, true),
        pass("t1", "c", 310.0, 0.0, 1000.0, true),
    ];
    let want = defects(&s, &c, &MergeRules::default());
    let (mut s2, mut c2) = (s.clone(), c.clone());
    s2.reverse();
    c2.rotate_left(1);
    assert_eq!(defects(&s2, &c2, &MergeRules::default()), want);
    assert_eq!(want.len(), 2);
}
