//! End to end, recorded run → windows: `axlewatch-sim render` then `axlewatch features`.
//! Every impact-type defect must show up in the window that holds it, at its chainage.

mod common;
use common::{bin, features_index};

use std::process::Command;

fn npy_f32(path: &std::path::Path) -> (Vec<usize>, Vec<f32>) {
    let b = std::fs::read(path).unwrap();
    let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
    let h = String::from_utf8_lossy(&b[10..10 + hlen]).to_string();
    let shape: Vec<usize> = h
        .split("'shape': (")
        .nth(1)
        .unwrap()
        .split(')')
        .next()
        .unwrap()
        .split(',')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    let data = b[10 + hlen..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    (shape, data)
}

#[test]
fn defects_appear_in_their_windows_at_their_chainage() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("short.log");
    common::render("simulator/scenarios/short.toml", &log);
    let out = dir.path().join("feat");
    let index = features_index(&log, &out, &["--png"]);
    let (shape, data) = npy_f32(&out.join("windows.npy"));
    let windows = index["windows"].as_array().unwrap();
    assert_eq!(shape, vec![windows.len(), 128, 256]);
    assert_eq!(index["feature_hash"].as_str().unwrap().len(), 16);
    // The chainage target (p95 ≤ 0.5 m against the rendered truth), which the
    // odometer scale from the axle spacing meets (GNSS alone: ~1 m on this run).
    let p95 = index["position_accuracy"]["chainage_error_p95_m"]
        .as_f64()
        .unwrap();
    assert!(p95 <= 0.5, "chainage error p95 {p95:.2} m");
    // Lat/lon on the GNSS fixes: the receiver's own error (metres, correlated over 20 s).
    let gnss_p95 = index["position_accuracy"]["latlon_error_p95_m"]
        .as_f64()
        .unwrap();
    // With the track map render wrote beside the log, the map's point at the chainage: the
    // issue's lat/lon target, p95 ≤ 1 m.
    let map = dir.path().join("short.route.geojson");
    let on_map = features_index(
        &log,
        &dir.path().join("mapped"),
        &["--route-start", "0", "--route", map.to_str().unwrap()],
    );
    let map_p95 = on_map["position_accuracy"]["latlon_error_p95_m"]
        .as_f64()
        .unwrap();
    assert!(
        map_p95 <= 1.0,
        "lat/lon error p95 on the map {map_p95:.2} m (on the fixes {gnss_p95:.2} m)"
    );
    // The start found from the fixes instead: the map removes their cross-track error, the
    // start carries their along-track error averaged over the run.
    let idx = features_index(
        &log,
        &dir.path().join("found"),
        &["--route-start", "gnss", "--route", map.to_str().unwrap()],
    );
    let found_p95 = idx["position_accuracy"]["latlon_error_p95_m"]
        .as_f64()
        .unwrap();
    assert!(
        found_p95 < gnss_p95,
        "start from the fixes: lat/lon p95 {found_p95:.2} m, fixes alone {gnss_p95:.2} m"
    );
    // Same windows, same chainages: the map moves only lat/lon.
    assert_eq!(
        on_map["windows"].as_array().unwrap().len(),
        index["windows"].as_array().unwrap().len()
    );
    let e = Command::new(bin("axlewatch"))
        .args([
            "features",
            log.to_str().unwrap(),
            "--quiet",
            "--route",
            "/nonexistent/r.geojson",
            "--out",
        ])
        .arg(dir.path().join("never"))
        .output()
        .unwrap();
    assert!(!e.status.success());
    let msg = String::from_utf8_lossy(&e.stderr);
    assert!(
        msg.contains("/nonexistent/r.geojson") && msg.contains("route"),
        "{msg}"
    );
    assert!(!dir.path().join("never").exists());
    // 300 m, windows of 6.4 m every 3.2 m, 8 channels (rear axles start 14.8 m later).
    for ch in 0..8 {
        let n = windows.iter().filter(|w| w["channel"] == ch).count();
        assert!((85..=93).contains(&n), "channel {ch}: {n} windows");
    }
    assert!(windows.iter().all(|w| w["usable"] == true));
    let cfg = &index["feature_config"];
    let (fmin, fmax, scales, columns) = (
        cfg["f_min_hz"].as_f64().unwrap(),
        cfg["f_max_hz"].as_f64().unwrap(),
        128,
        256,
    );
    let col_m = cfg["window_m"].as_f64().unwrap() / columns as f64;
    let rows: Vec<usize> = (0..scales)
        .filter(|&k| {
            let f = fmin * (fmax / fmin).powf(k as f64 / (scales - 1) as f64);
            (300.0..1200.0).contains(&f)
        })
        .collect();
    // Squat at 40 m (left), joint with gap at 120 m (right), squat at 270 m (right): axle 1.
    for (at, ch, tss) in [(40.0, 0, 2), (120.0, 1, 4), (270.0, 1, 9)] {
        let w = windows
            .iter()
            .find(|w| {
                w["channel"] == ch
                    && w["start_m"].as_f64().unwrap() <= at
                    && w["end_m"].as_f64().unwrap() > at
                    && w["tss"] == tss
            })
            .unwrap_or_else(|| panic!("no window with TSS{tss} over {at} m on channel {ch}"));
        let i = w["i"].as_u64().unwrap() as usize;
        let img = &data[i * scales * columns..(i + 1) * scales * columns];
        let profile: Vec<f32> = (0..columns)
            .map(|c| rows.iter().map(|&k| img[k * columns + c]).sum::<f32>() / rows.len() as f32)
            .collect();
        let (c, peak) = profile
            .iter()
            .enumerate()
            .fold((0, f32::MIN), |a, (j, &v)| if v > a.1 { (j, v) } else { a });
        let x = w["start_m"].as_f64().unwrap() + (c as f64 + 0.5) * col_m;
        let mut sorted = profile.clone();
        sorted.sort_by(f32::total_cmp);
        let median = sorted[columns / 2];
        assert!(
            peak - median > 0.5,
            "{at} m: peak {peak} vs median {median}"
        );
        // The chainage is good to centimetres (the axle-spacing scale); the band profile
        // peaks at the impact: the squats' within 2 cm, the joint's 0.39 m on, where the
        // wheel meets the far rail end of the 0.4 m dip.
        assert!((x - at).abs() < 0.5, "defect at {at} m shows at {x:.2} m");
    }
    // --png drew every window.
    let pngs: Vec<_> = std::fs::read_dir(out.join("png"))
        .unwrap()
        .flatten()
        .collect();
    assert_eq!(pngs.len(), windows.len());
    let first = std::fs::read(pngs[0].path()).unwrap();
    assert_eq!(&first[..8], b"\x89PNG\r\n\x1a\n");
    // Healthy windows are labelled TSS1.
    assert!(windows.iter().filter(|w| w["tss"] == 1).count() > 500);
}

#[test]
fn a_damaged_line_is_skipped_or_with_strict_refused_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("bad.log");
    std::fs::write(
        &log,
        "(1767225600.000300) can0 200##5000000000000000000000000\n\u{0}\u{1}binary\n",
    )
    .unwrap();
    let out = dir.path().join("o");
    let features = |strict: bool| {
        Command::new(bin("axlewatch"))
            .args(["features", log.to_str().unwrap(), "--quiet", "--out"])
            .arg(&out)
            .args(strict.then_some("--strict"))
            .output()
            .unwrap()
    };
    // By default the damaged line is skipped, named in a warning.
    let r = features(false);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert!(
        err.contains("skipped a damaged line") && err.contains("bad.log:2"),
        "{err}"
    );
    std::fs::remove_dir_all(&out).unwrap();
    // --strict refuses the file at that line, writing nothing.
    let r = features(true);
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(err.contains("bad.log:2"), "{err}");
    let left: Vec<_> = std::fs::read_dir(&out)
        .map(|d| d.flatten().map(|e| e.file_name()).collect())
        .unwrap_or_default();
    assert!(left.is_empty(), "nothing half-written: {left:?}");
}
