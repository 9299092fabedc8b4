use super::*;
use crate::route::RunStart;

fn with(text: &str, env: &[(&str, &str)]) -> Result<Settings, SettingsError> {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.toml");
    std::fs::write(&p, text).unwrap();
    Settings::load_with_env(
        Some(&p),
        env.iter().map(|(k, v)| (k.to_string(), v.to_string())),
    )
}

#[test]
fn the_shipped_example_is_the_defaults() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/axlewatch.toml");
    let mut s = Settings::load_with_env(Some(&p), []).unwrap();
    let d = Settings::default();
    // The example names where the package installs things (docs/deploy.md §1)...
    assert_eq!(
        s.model.path,
        Path::new("/usr/share/axlewatch/axlewatch-compact.onnx")
    );
    assert_eq!(s.journal.path, Path::new("/var/lib/axlewatch/alarms.db"));
    assert_eq!(s.iceoryx2.root_path, "/run/axlewatch/iceoryx2/");
    // ...(other paths are resolved against the file); every other value is the default.
    s.model.path = d.model.path.clone();
    s.journal.path = d.journal.path.clone();
    s.iceoryx2.root_path = d.iceoryx2.root_path.clone();
    s.output.alarms_jsonl = d.output.alarms_jsonl.clone();
    s.route.geojson = d.route.geojson.clone();
    s.can.interfaces = d.can.interfaces.clone();
    d.validate("defaults").unwrap();
    assert_eq!(s, d);
}

#[test]
fn environment_overrides_the_file() {
    let s = with(
        "[alarms]\nmin_confirmations = 3\n",
        &[
            ("AXLEWATCH__ALARMS__MIN_CONFIRMATIONS", "1"),
            ("AXLEWATCH__CAN__INTERFACES", "vcan0,vcan1"),
            ("OTHER__ALARMS__MIN_CONFIRMATIONS", "4"),
        ],
    )
    .unwrap();
    assert_eq!(s.alarms.min_confirmations, 1);
    assert_eq!(s.can.interfaces, vec!["vcan0", "vcan1"]);
}

#[test]
fn an_override_key_with_a_path_syntax_is_refused_not_allocated() {
    // Found by fuzzing: the config crate would size an array by the index and abort.
    let e = with("", &[("AXLEWATCH__CAN__INTERFACES[88888888888]", "x")])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("INTERFACES[88888888888]") && e.contains("not a setting"),
        "{e}"
    );
    assert!(with("", &[("AXLEWATCH__ALARMS.MIN_CONFIRMATIONS", "2")]).is_err());
}

#[test]
fn relative_paths_are_relative_to_the_file() {
    let s = with(
        "[journal]\npath = \"j/alarms.db\"\n[can]\nrecord_dir = \"rec\"\n",
        &[],
    )
    .unwrap();
    assert!(s.journal.path.ends_with("j/alarms.db") && s.journal.path.is_absolute());
    assert!(s.can.record_dir.ends_with("rec") && s.can.record_dir.is_absolute());
}

#[test]
fn unknown_keys_and_bad_values_name_key_value_and_file() {
    let e = with("[alarms]\nmin_confirmation = 2\n", &[])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("a.toml") && e.contains("min_confirmation"),
        "{e}"
    );
    let e = with("[alarm]\n", &[]).unwrap_err().to_string();
    assert!(e.contains("a.toml") && e.contains("alarm"), "{e}");
    let e = with("[alarms]\nmin_confirmations = 7\n", &[])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("a.toml") && e.contains("alarms.min_confirmations = 7"),
        "{e}"
    );
    let e = with("[alarms]\nhigh_confidence = \"high\"\n", &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("a.toml") && e.contains("high_confidence"), "{e}");
    let e = with("[model]\nsha256 = \"abc\"\n", &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("model.sha256 = \"abc\""), "{e}");
    let e = with("[features]\nf_max_hz = 9000.0\n", &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("features.f_max_hz = 9000"), "{e}");
    let e = with("[vehicle]\ngnss_antenna_m = 40.0\n", &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("vehicle.gnss_antenna_m = 40"), "{e}");
    let e = with("[can]\nrecord_file_mb = 2000\nrecord_max_gb = 1.5\n", &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("can.record_max_gb = 1.5"), "{e}");
    let e = with("[can]\nrecord_file_mb = 0\n", &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("can.record_file_mb = 0"), "{e}");
    let e = with("", &[("AXLEWATCH__ALARMS__MERGE_RADIUS_M", "-1")])
        .unwrap_err()
        .to_string();
    assert!(e.contains("alarms.merge_radius_m = -1"), "{e}");
    for root in ["run/iox/", "/run/iox", "/run/i ox/", "/run/iøx/"] {
        let e = with("", &[("AXLEWATCH__ICEORYX2__ROOT_PATH", root)])
            .unwrap_err()
            .to_string();
        assert!(e.contains(&format!("iceoryx2.root_path = {root:?}")), "{e}");
    }
    let s = with(
        "[iceoryx2]\nroot_path = \"/run/axlewatch/iceoryx2/\"\n",
        &[],
    )
    .unwrap();
    assert_eq!(s.iceoryx2.root_path, "/run/axlewatch/iceoryx2/");
    let e = Settings::load_with_env(Some(Path::new("/nonexistent/x.toml")), [])
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/x.toml"), "{e}");
}

#[test]
fn the_route_map_is_built_from_its_settings_and_its_faults_name_key_file_and_value() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("a.toml");
    // The settings are plain data; building them reads and checks the map.
    let load = |text: &str| {
        std::fs::write(&cfg, text).unwrap();
        let s = Settings::load_with_env(Some(&cfg), []).unwrap();
        s.route.build(&cfg.display().to_string())
    };
    std::fs::write(
        dir.path().join("line.geojson"),
        r#"{"type":"LineString","coordinates":[[121.4,31.2],[121.41,31.2]]}"#,
    )
    .unwrap();
    let map = load("[route]\ngeojson = \"line.geojson\"\nstart_m = 100.0\n")
        .unwrap()
        .expect("a map");
    assert_eq!(
        map.start,
        Some(RunStart {
            start_m: 100.0,
            reverse: false
        })
    );
    let from_fixes = load("[route]\ngeojson = \"line.geojson\"\n")
        .unwrap()
        .unwrap();
    assert_eq!(from_fixes.start, None, "absent: from the fixes");
    assert!((map.route.length_m() - 952.0).abs() < 2.0);
    assert!(Settings::default().route.build("").unwrap().is_none());
    let e = load("[route]\ngeojson = \"none.geojson\"\n")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("a.toml") && e.contains("route.geojson") && e.contains("none.geojson"),
        "{e}"
    );
    let e = load("[route]\ngeojson = \"line.geojson\"\nstart_m = 2000.0\n")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("route.start_m = 2000") && e.contains("0 to 95"),
        "{e}"
    );
}
