use super::*;
use crate::alarm::Rail;
use crate::journal::FieldVerdict;

fn alarm(id: &str, lat: f64) -> Alarm {
    Alarm {
        time_utc: "2026-01-01T00:00:19.993Z".into(),
        time_s: 1_767_225_619.993,
        lat,
        lon: 121.402_271_784_192_46,
        position_sigma_m: 0.25,
        route_chainage_m: Some(1249.9875),
        route_rail: Some(Rail::Right),
        line: Some("Line 2, \"east\"".into()),
        track: Some("1".into()),
        km: Some(13.7499875),
        revision: 2,
        speed_mps: 13.5,
        axles: vec![1, 2, 4],
        tss: 4,
        class: "rail joints".into(),
        confidence: 0.96,
        confirmations: 3,
        model: "m & <v8>".into(),
        ..Alarm::for_test(id, 249.9875)
    }
}

fn verdict() -> Ack {
    Ack {
        alarm_id: "run:L:249.988".into(),
        verdict: FieldVerdict::False,
        note: Some("no joint here, a weld; see photo 12".into()),
        time_utc: "2026-01-02T08:00:00.000Z".into(),
        time_s: 1_767_340_800.0,
    }
}

#[test]
fn csv_has_every_column_and_reads_back_as_written() {
    let alarms = [
        alarm("run:L:249.988", 31.201_127_359_429_82),
        alarm("run:R:5", f64::NAN),
    ];
    let verdicts = HashMap::from([(alarms[0].id.clone(), verdict())]);
    let rows = with_verdicts(&alarms, &verdicts);
    let mut out = Vec::new();
    write_csv(&rows, &mut out).unwrap();
    let mut r = csv::Reader::from_reader(out.as_slice());
    let header: Vec<String> = r.headers().unwrap().iter().map(str::to_string).collect();
    let expect: Vec<&str> = Alarm::columns()
        .iter()
        .chain(&VERDICT_COLUMNS)
        .copied()
        .collect();
    assert_eq!(header, expect);
    let records: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
    assert_eq!(records.len(), 2);
    let col = |rec: &csv::StringRecord, name: &str| {
        rec[header.iter().position(|h| h == name).unwrap()].to_string()
    };
    let first = &records[0];
    assert_eq!(col(first, "line"), "Line 2, \"east\"");
    assert_eq!(col(first, "km").parse::<f64>().unwrap(), 13.7499875);
    assert_eq!(col(first, "lat").parse::<f64>().unwrap(), alarms[0].lat);
    assert_eq!(
        (col(first, "route_rail"), col(first, "rail")),
        ("right".into(), "left".into())
    );
    assert_eq!(col(first, "axles"), "1 2 4");
    assert_eq!(col(first, "verdict"), "false");
    assert_eq!(
        col(first, "verdict_note"),
        "no joint here, a weld; see photo 12"
    );
    // No position, no verdict: empty cells, not "NaN".
    assert_eq!(
        (col(&records[1], "lat"), col(&records[1], "verdict")),
        (String::new(), String::new())
    );
}

#[test]
fn kml_is_well_formed_with_one_placemark_per_placed_alarm() {
    let alarms = [
        alarm("run:L:249.988", 31.2011),
        alarm("run:R:5", f64::NAN),
        alarm("c", 31.3),
    ];
    let verdicts = HashMap::from([(alarms[0].id.clone(), verdict())]);
    let mut out = Vec::new();
    let left_out = write_kml(&with_verdicts(&alarms, &verdicts), &mut out).unwrap();
    assert_eq!(left_out, 1);
    let mut reader = quick_xml::Reader::from_reader(out.as_slice());
    let (mut buf, mut placemarks, mut names, mut coords) = (Vec::new(), 0, Vec::new(), Vec::new());
    let mut inside = String::new();
    loop {
        match reader.read_event_into(&mut buf).expect("well-formed XML") {
            quick_xml::events::Event::Start(e) => {
                inside = String::from_utf8(e.name().as_ref().to_vec()).unwrap();
                placemarks += usize::from(inside == "Placemark");
            }
            quick_xml::events::Event::Text(t) => {
                let text = t.xml_content().unwrap().into_owned();
                match inside.as_str() {
                    "name" => names.push(text),
                    "coordinates" => coords.push(text),
                    _ => {}
                }
            }
            quick_xml::events::Event::End(_) => inside.clear(),
            quick_xml::events::Event::Eof => break,
            _ => {}
        }
        buf.clear();
    }
    assert_eq!(placemarks, 2);
    // The document's name, then the placemarks': in the map's direction, with the verdict.
    assert_eq!(names[1], "TSS4 rail joints, km 13.7500, right rail [false]");
    assert_eq!(coords[0], "121.40227178419246,31.2011,0");
    let text = String::from_utf8(out).unwrap();
    assert!(text.contains("m &amp; &lt;v8&gt;"), "{text}");
}

#[test]
fn geojson_keeps_an_unplaced_alarm_and_carries_the_verdict() {
    let alarms = [alarm("a", 31.2), alarm("b", f64::NAN)];
    let mut v = verdict();
    v.alarm_id = "b".into();
    let verdicts = HashMap::from([("b".to_string(), v)]);
    let GeoJson::FeatureCollection(c) = to_geojson(&with_verdicts(&alarms, &verdicts)) else {
        panic!("a FeatureCollection")
    };
    assert_eq!(c.features.len(), 2);
    assert!(c.features[0].geometry.is_some() && c.features[1].geometry.is_none());
    assert_eq!(c.features[1].property("verdict").unwrap(), "false");
    assert_eq!(c.features[0].property("km").unwrap(), 13.7499875);
    assert!(c.features[0].property("verdict").is_none());
}
