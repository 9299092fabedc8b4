use super::*;

pub(crate) const EXAMPLE: &str = r#"
seed = 7
sample_rate_hz = 10240
[vehicle]
preset = "metro-b"
payload = "aw2"
[track]
length_m = 2000.0
irregularity = "good"
fastener_spacing_m = 0.6
origin = { lat = 31.2000, lon = 121.4000 }
heading_deg = 90.0
[[speed]]
at_m = 0.0
mps = 15.0
[[speed]]
at_m = 2000.0
mps = 20.0
[[defect]]
kind = "squat"
at_m = 412.0
rail = "left"
length_mm = 30.0
depth_mm = 0.3
[[defect]]
kind = "corrugation"
at_m = 800.0
rail = "both"
extent_m = 6.0
wavelength_mm = 100.0
depth_mm = 0.2
[[defect]]
kind = "fastener"
at_m = 1200.0
rail = "both"
count = 2
stiffness_factor = 0.1
damping_factor = 0.1
[[defect]]
kind = "weld"
at_m = 1500.0
rail = "left"
length_mm = 500.0
height_mm = -1.2
[[defect]]
kind = "joint"
at_m = 1800.0
rail = "right"
length_mm = 400.0
depth_mm = 2.0
"#;

fn parse(text: &str) -> Result<Scenario, ScenarioError> {
    Scenario::from_toml_str(text, "test.toml")
}

fn err(text: &str) -> String {
    parse(text).unwrap_err().to_string()
}

#[test]
fn issue_example_parses() {
    let s = parse(EXAMPLE).unwrap();
    assert_eq!(s.seed, 7);
    assert_eq!(s.vehicle.payload, Payload::Aw2);
    assert_eq!(s.defect.len(), 5);
    assert_eq!(s.defect[1].kind(), DefectKind::Corrugation);
    assert!((s.speed_at(1000.0) - 17.5).abs() < 1e-12);
    assert_eq!(s.speed_at(-5.0), 15.0);
    assert_eq!(s.speed_at(5000.0), 20.0);
}

#[test]
fn unknown_kind_is_rejected_with_its_name() {
    let e = err(&EXAMPLE.replace("kind = \"squat\"", "kind = \"sqaut\""));
    assert!(e.contains("sqaut"), "{e}");
}

#[test]
fn unknown_field_is_rejected_with_its_name() {
    let e = err(&EXAMPLE.replace("depth_mm = 0.3", "depht_mm = 0.3"));
    assert!(e.contains("depht_mm"), "{e}");
    let e = err(&EXAMPLE.replace("length_m = 2000.0", "length_m = 2000.0\nlenght = 3"));
    assert!(e.contains("lenght"), "{e}");
}

#[test]
fn unknown_preset_is_rejected() {
    let e = err(&EXAMPLE.replace("metro-b", "metro-x"));
    assert!(e.contains("metro-x"), "{e}");
}

#[test]
fn negative_or_zero_sizes_are_rejected_naming_field_and_value() {
    let e = err(&EXAMPLE.replace("depth_mm = 0.3", "depth_mm = -0.3"));
    assert!(
        e.contains("defect[0].depth_mm") && e.contains("-0.3"),
        "{e}"
    );
    let e = err(&EXAMPLE.replace("length_mm = 30.0", "length_mm = 0.0"));
    assert!(e.contains("defect[0].length_mm") && e.contains('0'), "{e}");
    let e = err(&EXAMPLE.replace("extent_m = 6.0", "extent_m = -1.0"));
    assert!(e.contains("defect[1].extent_m"), "{e}");
    let e = err(&EXAMPLE.replace("length_m = 2000.0", "length_m = 0.0"));
    assert!(e.contains("track.length_m"), "{e}");
    let e = err(&EXAMPLE.replace("height_mm = -1.2", "height_mm = 0.0"));
    assert!(e.contains("defect[3].height_mm"), "{e}");
    let e = err(&EXAMPLE.replace("stiffness_factor = 0.1", "stiffness_factor = -0.1"));
    assert!(e.contains("defect[2].stiffness_factor"), "{e}");
    let e = err(&EXAMPLE.replace("count = 2", "count = 0"));
    assert!(e.contains("defect[2].count"), "{e}");
}

#[test]
fn non_positive_speed_is_rejected() {
    let e = err(&EXAMPLE.replace("mps = 15.0", "mps = 0.0"));
    assert!(e.contains("speed[0].mps") && e.contains("> 0"), "{e}");
    let e = err(&EXAMPLE.replace("mps = 20.0", "mps = -3.0"));
    assert!(e.contains("speed[1].mps") && e.contains("-3"), "{e}");
}

#[test]
fn defect_outside_the_track_is_rejected() {
    let e = err(&EXAMPLE.replace("at_m = 412.0", "at_m = 2412.0"));
    assert!(e.contains("defect[0].at_m") && e.contains("2412"), "{e}");
    let e = err(&EXAMPLE.replace("at_m = 800.0", "at_m = 1.0"));
    assert!(e.contains("defect[1].at_m"), "{e}");
}

#[test]
fn speed_points_must_increase() {
    let e = err(&EXAMPLE.replace("at_m = 2000.0\nmps = 20.0", "at_m = 0.0\nmps = 20.0"));
    assert!(e.contains("speed[1].at_m"), "{e}");
}

#[test]
fn wheel_defects_are_checked() {
    let ok = format!("{EXAMPLE}\n[[wheel]]\naxle = 1\nrail = \"left\"\nflat_length_mm = 40.0\n");
    assert_eq!(parse(&ok).unwrap().wheel.len(), 1);
    let e = err(&ok.replace("axle = 1", "axle = 5"));
    assert!(e.contains("wheel[0].axle") && e.contains('5'), "{e}");
}

#[test]
fn malformed_toml_reports_line() {
    let e = err("seed = \n");
    assert!(e.contains("test.toml") && e.contains("line 1"), "{e}");
}
