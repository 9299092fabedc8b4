//! The `axlewatch-sim` command line: outputs, errors, exit codes.

use std::path::Path;
use std::process::Command;

fn sim() -> Command {
    Command::new(env!("CARGO_BIN_EXE_axlewatch-sim"))
}

/// Shape and Fortran flag from an .npy header.
fn npy_shape(path: &Path) -> (String, bool, usize) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..6], b"\x93NUMPY", "{}", path.display());
    let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
    let h = String::from_utf8_lossy(&b[10..10 + hlen]).to_string();
    let shape = h
        .split("'shape': ")
        .nth(1)
        .unwrap()
        .split(')')
        .next()
        .unwrap()
        .trim_start_matches('(')
        .to_string();
    (
        shape,
        h.contains("'fortran_order': True"),
        b.len() - 10 - hlen,
    )
}

fn read_f64(path: &Path) -> Vec<f64> {
    let b = std::fs::read(path).unwrap();
    let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
    b[10 + hlen..]
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

#[test]
fn signals_writes_every_file_with_consistent_shapes() {
    let dir = tempfile::tempdir().unwrap();
    let scen = dir.path().join("s.toml");
    std::fs::write(
        &scen,
        "seed = 4\n[vehicle]\npreset = \"metro-b\"\n[track]\nlength_m = 60.0\n[[speed]]\nat_m = 0.0\nmps = 15.0\n\
         [[defect]]\nkind = \"squat\"\nat_m = 30.0\nrail = \"right\"\n\
         [[defect]]\nkind = \"fastener\"\nat_m = 30.0\nrail = \"right\"\ncount = 1\nstiffness_factor = 0.2\ndamping_factor = 0.2\n",
    )
    .unwrap();
    let out = dir.path().join("out");
    let st = sim()
        .args([
            "signals",
            scen.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ])
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let (shape, fortran, bytes) = npy_shape(&out.join("accel.npy"));
    let n: usize = shape.split(", ").nth(1).unwrap().parse().unwrap();
    assert!(
        shape.starts_with("8, ") && fortran && bytes == 8 * 4 * n,
        "{shape}"
    );
    // 60 m at 15 m/s: 4 s at 10240 Hz.
    assert!((n as f64 - 4.0 * 10240.0).abs() < 200.0, "{n}");
    for (f, size) in [
        ("time_s.npy", 8),
        ("chainage_m.npy", 8),
        ("speed_mps.npy", 4),
    ] {
        let (s, fo, b) = npy_shape(&out.join(f));
        assert_eq!((s, fo, b), (format!("{n},"), false, size * n), "{f}");
    }
    let t = read_f64(&out.join("time_s.npy"));
    assert!((t[1] - t[0] - 1.0 / 10240.0).abs() < 1e-9 && t[0] == 0.0);
    let x = read_f64(&out.join("chainage_m.npy"));
    assert!(x.windows(2).all(|w| w[1] > w[0]) && x[0] >= 0.0 && *x.last().unwrap() < 60.0);
    let ch: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("channels.json")).unwrap()).unwrap();
    assert_eq!(ch["channels"][0], "axle1-left");
    assert_eq!(ch["channels"].as_array().unwrap().len(), 8);
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("truth.json")).unwrap()).unwrap();
    let d = truth["defects"].as_array().unwrap();
    assert_eq!(d.len(), 2);
    assert!(
        d.iter().all(|d| d["tss"] == 9),
        "squat on a loose fastener is TSS9: {d:?}"
    );
    assert!(d
        .iter()
        .all(|d| d["lat"].is_number() && d["lon"].is_number() && d["start_m"].is_number()));
    assert_no_partial_files(&out);
}

#[test]
fn invalid_scenario_fails_naming_field_and_value_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let scen = dir.path().join("bad.toml");
    std::fs::write(
        &scen,
        "seed = 4\n[vehicle]\npreset = \"metro-b\"\n[track]\nlength_m = 60.0\n[[speed]]\nat_m = 0.0\nmps = -2.0\n",
    )
    .unwrap();
    let out = dir.path().join("out");
    let st = sim()
        .args([
            "signals",
            scen.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&st.stderr);
    assert_eq!(st.status.code(), Some(2), "{err}");
    assert!(
        err.contains("speed[0].mps") && err.contains("-2") && err.contains("bad.toml"),
        "{err}"
    );
    assert!(!out.exists());
    let st = sim()
        .args([
            "signals",
            "/nonexistent.toml",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(st.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&st.stderr).contains("/nonexistent.toml"));
}

#[test]
fn validate_json_lists_every_check_and_exit_code_follows_them() {
    let st = sim()
        .args(["validate", "--format", "json"])
        .output()
        .unwrap();
    let checks: serde_json::Value = serde_json::from_slice(&st.stdout).unwrap();
    let checks = checks.as_array().unwrap();
    assert!(checks.len() >= 19);
    for c in checks {
        assert!(
            c["value"].is_number() && c["reference"].is_number() && c["tolerance"].is_string(),
            "{c}"
        );
    }
    // Only graded checks decide the exit code; at least the signatures' dominant
    // frequencies are reported ungraded.
    assert!(checks.iter().any(|c| c["graded"] == false));
    let all_pass = checks
        .iter()
        .all(|c| c["pass"] == true || c["graded"] == false);
    assert_eq!(st.status.code(), Some(if all_pass { 0 } else { 1 }));
}

#[test]
fn play_rejects_a_garbage_log_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("bad.log");
    std::fs::write(
        &log,
        "(1767225600.000300) can0 200##5000000000000000000000000\nnot a frame\n",
    )
    .unwrap();
    let st = sim()
        .args([
            "play",
            log.to_str().unwrap(),
            "--iface",
            "vcan9",
            "--rate",
            "0",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&st.stderr);
    assert_eq!(st.status.code(), Some(2), "{err}");
    // Either the missing interface is reported when the first frame is sent, or the bad line.
    assert!(err.contains("vcan9") || err.contains("bad.log:2"), "{err}");
    std::fs::write(&log, "garbage\n").unwrap();
    let st = sim()
        .args(["play", log.to_str().unwrap(), "--iface", "vcan9"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&st.stderr);
    assert_eq!(st.status.code(), Some(2));
    assert!(
        err.contains("bad.log:1") && err.contains("expected '(' timestamp"),
        "{err}"
    );
}

#[test]
fn render_writes_a_candump_log_and_its_truth() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("RUN.log");
    let st = sim()
        .args([
            "render",
            concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/vcan.toml"),
            "--quiet",
            "--iface",
            "can3",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let text = std::fs::read_to_string(&out).unwrap();
    let first = text.lines().next().unwrap();
    assert!(
        first.starts_with("(1767225600.") && first.contains(" can3 "),
        "{first}"
    );
    assert!(
        text.lines().any(|l| l.contains(" can4 10")),
        "channels 4..7 on the next interface"
    );
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("RUN.truth.json")).unwrap()).unwrap();
    assert_eq!(truth["defects"][0]["kind"], "squat");
    assert_no_partial_files(dir.path());
}

/// A pass over a track file, dated: its log's clock starts at the date and its truth holds
/// the squat as grown by then.
#[test]
fn a_dated_pass_over_a_track_file_renders_at_its_date_with_its_defects_grown() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("line.toml"),
        "[track]\nlength_m = 60.0\nseed = 5\nsurveyed = \"2027-01-01\"\n\
         [[defect]]\nkind = \"squat\"\nat_m = 30.0\nrail = \"left\"\ndepth_mm = 0.2\n\
         [[growth]]\nat_m = 30.0\nrail = \"left\"\ndepth_mm_per_month = 0.1\n",
    )
    .unwrap();
    std::fs::write(
        d.join("pass.toml"),
        "track_file = \"line.toml\"\nseed = 9\ndate = \"2027-03-02T08:00:00Z\"\n\
         [vehicle]\npreset = \"metro-b\"\n[[speed]]\nat_m = 0.0\nmps = 15.0\n",
    )
    .unwrap();
    let o = sim()
        .args(["render", "--quiet", "--out"])
        .arg(d.join("p.log"))
        .arg(d.join("pass.toml"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let start = 1_803_974_400; // 2027-03-02T08:00:00Z
    let text = std::fs::read_to_string(d.join("p.log")).unwrap();
    let first = text.lines().next().unwrap();
    assert!(first.starts_with(&format!("({start}.")), "{first}");
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("p.truth.json")).unwrap()).unwrap();
    assert_eq!(truth["start_unix_s"], start);
    assert_eq!(
        (truth["seed"].as_u64(), truth["track_seed"].as_u64()),
        (Some(9), Some(5))
    );
    // 60⅓ days of 0.1 mm a (mean Gregorian) month.
    let depth = truth["defects"][0]["depth_mm"].as_f64().unwrap();
    let months = (60.0 + 8.0 / 24.0) / 30.436875;
    assert!((depth - (0.2 + 0.1 * months)).abs() < 1e-9, "{depth}");
}

/// Out and back over one track file: both renders write the track's map; the way back
/// starts at the track's far end and meets each defect at the mirrored chainage on the other
/// rail (as the run sees its sides).
#[test]
fn a_pass_the_other_way_runs_the_same_track_from_its_far_end() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("line.toml"),
        "[track]\nlength_m = 200.0\nseed = 5\nheading_deg = 30.0\n\
         [[defect]]\nkind = \"squat\"\nat_m = 50.0\nrail = \"left\"\n\
         [[defect]]\nkind = \"joint\"\nat_m = 120.0\nrail = \"right\"\nstep_mm = 0.4\n",
    )
    .unwrap();
    let truth_of = |name: &str, direction: &str| -> serde_json::Value {
        std::fs::write(
            d.join(format!("{name}.toml")),
            format!(
                "track_file = \"line.toml\"\nseed = 9\ndirection = \"{direction}\"\n\
                 [vehicle]\npreset = \"metro-b\"\n[[speed]]\nat_m = 0.0\nmps = 15.0\n"
            ),
        )
        .unwrap();
        let o = sim()
            .args(["render", "--quiet", "--out"])
            .arg(d.join(format!("{name}.log")))
            .arg(d.join(format!("{name}.toml")))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&std::fs::read(d.join(format!("{name}.truth.json"))).unwrap())
            .unwrap()
    };
    let (out, back) = (
        truth_of("out", "increasing"),
        truth_of("back", "decreasing"),
    );
    assert_eq!(
        std::fs::read(d.join("out.route.geojson")).unwrap(),
        std::fs::read(d.join("back.route.geojson")).unwrap(),
        "one track, one map"
    );
    assert_eq!(back["direction"], "decreasing");
    let site = |t: &serde_json::Value, k: usize| {
        let x = &t["defects"][k];
        (
            x["kind"].as_str().unwrap().to_string(),
            x["rail"].as_str().unwrap().to_string(),
            0.5 * (x["start_m"].as_f64().unwrap() + x["end_m"].as_f64().unwrap()),
            (x["lat"].as_f64().unwrap(), x["lon"].as_f64().unwrap()),
        )
    };
    // The way back meets the joint first, at 200 − 120 m, on its left.
    let (joint, squat) = (site(&back, 0), site(&back, 1));
    assert_eq!((joint.0.as_str(), joint.1.as_str()), ("joint", "left"));
    assert!((joint.2 - 80.0).abs() < 1e-9 && (squat.2 - 150.0).abs() < 1e-9);
    assert_eq!((squat.0.as_str(), squat.1.as_str()), ("squat", "right"));
    // … where the way out has them on the ground.
    let near = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).abs() < 1e-7 && (a.1 - b.1).abs() < 1e-7;
    assert!(near(joint.3, site(&out, 1).3) && near(squat.3, site(&out, 0).3));
    let start = &back["trajectory"][0];
    let last = out["trajectory"]
        .as_array()
        .unwrap()
        .last()
        .unwrap()
        .clone();
    assert!(
        (start[2].as_f64().unwrap() - last[2].as_f64().unwrap()).abs() < 2e-5
            && (start[3].as_f64().unwrap() - last[3].as_f64().unwrap()).abs() < 2e-5,
        "the way back starts where the way out ended: {start} {last}"
    );
}

#[test]
fn render_with_assets_writes_a_map_listing_the_welds_and_joints() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("RUN.log");
    let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/short.toml");
    let st = sim()
        .args(["render", scenario, "--quiet", "--assets", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("RUN.truth.json")).unwrap()).unwrap();
    let mut expect: Vec<(String, f64)> = Vec::new();
    for d in truth["defects"].as_array().unwrap() {
        let kind = match d["kind"].as_str().unwrap() {
            "weld" => "weld",
            "joint" | "joint_squat" => "joint",
            _ => continue,
        };
        let at = 0.5 * (d["start_m"].as_f64().unwrap() + d["end_m"].as_f64().unwrap());
        if !expect
            .iter()
            .any(|(k, a)| k == kind && (a - at).abs() < 1.0)
        {
            expect.push((kind.to_string(), at));
        }
    }
    assert!(expect.len() >= 2, "{expect:?}");
    let map =
        axlewatch_position::route::Route::from_geojson(&dir.path().join("RUN.assets.geojson"))
            .unwrap();
    let line =
        axlewatch_position::route::Route::from_geojson(&dir.path().join("RUN.route.geojson"))
            .unwrap();
    assert!((map.length_m() - line.length_m()).abs() < 1e-9);
    let mut got: Vec<(String, f64)> = map
        .landmarks()
        .iter()
        .map(|l| {
            let k = serde_json::to_value(l.kind).unwrap();
            (k.as_str().unwrap().to_string(), l.route_chainage_m)
        })
        .collect();
    got.sort_by(|a, b| a.1.total_cmp(&b.1));
    expect.sort_by(|a, b| a.1.total_cmp(&b.1));
    assert_eq!(got.len(), expect.len(), "{got:?} vs {expect:?}");
    for (g, e) in got.iter().zip(&expect) {
        assert!(
            g.0 == e.0 && (g.1 - e.1).abs() < 1e-9,
            "{got:?} vs {expect:?}"
        );
    }
    // A share outside [0, 1] is refused, naming it.
    let st = sim()
        .args([
            "render",
            scenario,
            "--quiet",
            "--assets",
            "--assets-missing",
            "1.5",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(st.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&st.stderr).contains("\"1.5\" is not a share"));
}

#[test]
fn dataset_is_balanced_and_the_same_whatever_the_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, threads: &str| {
        let out = dir.path().join(name);
        let st = sim()
            .args([
                "dataset",
                "--n",
                "20",
                "--seed",
                "9",
                "--quiet",
                "--threads",
                threads,
                "--out",
            ])
            .arg(&out)
            .output()
            .unwrap();
        assert!(
            st.status.success(),
            "{}",
            String::from_utf8_lossy(&st.stderr)
        );
        out
    };
    let a = run("a", "2");
    let b = run("b", "1");
    for f in ["features_000.npy", "labels_000.npy", "meta.jsonl"] {
        assert!(
            std::fs::read(a.join(f)).unwrap() == std::fs::read(b.join(f)).unwrap(),
            "{f} differs"
        );
    }
    let (shape, _, _) = npy_shape(&a.join("features_000.npy"));
    assert_eq!(shape, "20, 128, 256");
    let labels = std::fs::read(a.join("labels_000.npy")).unwrap();
    let hlen = u16::from_le_bytes([labels[8], labels[9]]) as usize;
    let mut counts = [0; 11];
    for &l in &labels[10 + hlen..] {
        counts[l as usize] += 1;
    }
    assert_eq!(&counts[1..], &[2; 10]);
    let doc: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(doc["feature_hash"].as_str().unwrap().len(), 16);
    assert_eq!(doc["windows_per_site"], 2);
    // At most two windows of any one defect site (run, site).
    let mut per_site = std::collections::BTreeMap::new();
    for line in std::fs::read_to_string(a.join("meta.jsonl"))
        .unwrap()
        .lines()
    {
        let m: serde_json::Value = serde_json::from_str(line).unwrap();
        let key = (
            m["meta"]["scenario"].as_u64().unwrap(),
            m["meta"]["site"].as_u64().unwrap(),
        );
        *per_site.entry(key).or_insert(0) += 1;
    }
    assert!(per_site.values().all(|&c| c <= 2), "{per_site:?}");
    assert!(per_site.len() >= 10, "{per_site:?}");
    // Bad options: exit 2, the message names the value.
    let refused = |option: &str, value: &str, name: &str, needle: &str| {
        let st = sim()
            .args([
                "dataset", "--n", "20", "--seed", "1", option, value, "--out",
            ])
            .arg(dir.path().join(name))
            .output()
            .unwrap();
        assert_eq!(st.status.code(), Some(2), "{option} {value}");
        let err = String::from_utf8_lossy(&st.stderr);
        assert!(err.contains(needle), "{option} {value}: {err}");
    };
    refused("--windows-per-site", "0", "d", "--windows-per-site 0");
    refused("--payload", "aw9", "c", "aw9");
}

/// A closed standard output (`axlewatch-sim … | head`) ends the tool as it ends other Unix
/// tools, by SIGPIPE, not with a panic and a backtrace from `println!`.
#[test]
fn closed_stdout_ends_the_tool_quietly() {
    use std::os::unix::process::ExitStatusExt;
    // The reading end is closed before the tool starts: no race with its first write.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let st = sim()
        .args(["bench", "--length-m", "50"])
        .stdout(writer)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&st.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(st.status.signal(), Some(13), "{:?} {stderr}", st.status);
}

#[test]
fn route_writes_a_deterministic_valid_scenario_with_the_wheels_asked_for() {
    let dir = tempfile::tempdir().unwrap();
    let write = |seed: &str, name: &str, extra: &[&str]| {
        let p = dir.path().join(name);
        let st = sim()
            .args(["route", "--seed", seed, "--km", "2", "--out"])
            .arg(&p)
            .args(extra)
            .status()
            .unwrap();
        assert!(st.success());
        std::fs::read_to_string(p).unwrap()
    };
    let a = write(
        "5",
        "a.toml",
        &["--wheel", "flat", "--wheel", "out-of-round"],
    );
    let b = write(
        "5",
        "b.toml",
        &["--wheel", "flat", "--wheel", "out-of-round"],
    );
    assert_eq!(a, b, "a seed is a route");
    assert_ne!(a, write("6", "c.toml", &[]));
    assert_eq!(a.matches("[[wheel]]").count(), 2, "{a}");
    assert!(
        a.contains("flat_length_mm") && a.contains("oor_order"),
        "{a}"
    );
    assert!(a.contains("length_m = 2000.0"), "{a}");
    // The render of it lists the wheels in its truth.
    let log = dir.path().join("a.log");
    let st = sim()
        .arg("render")
        .arg(dir.path().join("a.toml"))
        .arg("--out")
        .arg(&log)
        .arg("--quiet")
        .status()
        .unwrap();
    assert!(st.success());
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("a.truth.json")).unwrap())
            .unwrap();
    let kinds: Vec<&str> = truth["wheels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w["defect"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["wheel_flat", "out_of_round"]);
    // Bad options are refused naming the value, nothing written.
    for (args, needle) in [
        (vec!["--km", "0.1"], "0.1"),
        (vec!["--km", "2", "--irregularity", "bumpy"], "bumpy"),
    ] {
        let out = dir.path().join("bad.toml");
        let o = sim()
            .args(["route", "--seed", "1", "--out"])
            .arg(&out)
            .args(&args)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!out.exists());
    }
}

/// Every output was committed: no `*.partial` file is left in `dir`.
fn assert_no_partial_files(dir: &Path) {
    let left: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .filter(|n| n.to_string_lossy().ends_with(".partial"))
        .collect();
    assert!(left.is_empty(), "partial files left: {left:?}");
}
