use super::*;

#[test]
fn clock_sync_finds_offset_and_drift_under_latency_jitter() {
    let mut c = ClockSync::new(1 << 24);
    let drift = 40e-6;
    let mut worst = 0.0f64;
    let mut lcg = 12345u64;
    for i in 0..20_000 {
        let sensor = i as f64 * 0.0028;
        lcg = lcg
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let latency = 0.0002 + 0.001 * ((lcg >> 33) as f64 / (1u64 << 31) as f64);
        let host = 1000.0 + sensor * (1.0 - drift) + latency;
        let raw = ((sensor * 1e6).round() as u64 % (1 << 24)) as u32;
        let s = c.unwrap_s(raw);
        assert!((s - sensor).abs() < 1e-6);
        c.observe(s, host);
        if i > 5000 {
            worst = worst.max((c.host_s(s) - (1000.0 + sensor * (1.0 - drift) + 0.0002)).abs());
        }
    }
    assert!(worst < 1e-4, "worst host-time error {worst}");
}

#[test]
fn implausible_odometry_and_gnss_are_refused_and_real_resets_accepted() {
    let mut f = PositionFusion::default();
    for i in 0..100 {
        let t = i as f64 * 0.01;
        f.odometry(t, (t * 20_000.0) as u32, 20.0, false);
        f.gnss(t, 31.2 + t * 20.0 / 111_320.0, 121.4, true);
    }
    let before = f.at(0.99).chainage_m;
    // One corrupted reading: 2,000 km in 10 ms; one fix 30 km away.
    f.odometry(1.0, 2_000_000_000, 20.0, false);
    f.gnss(1.0, 31.5, 121.4, true);
    assert_eq!((f.rejected_odometry, f.rejected_gnss), (1, 1));
    f.odometry(1.01, 20_200, 20.0, false);
    assert!(
        (f.at(1.01).chainage_m - before - 0.4).abs() < 0.05,
        "{:?}",
        f.at(1.01)
    );
    // A counter reset, confirmed by the readings after it, is accepted.
    for k in 0..5 {
        f.odometry(1.02 + k as f64 * 0.01, 5_000_000 + k * 200, 20.0, false);
    }
    assert!(f.rejected_odometry >= 3);
    let c = f.at(1.06).chainage_m;
    assert!(
        (c - before).abs() < 5.0,
        "chainage continues across the reset: {c} vs {before}"
    );
}

#[test]
fn along_agrees_with_the_full_position_and_the_odometry_gap() {
    let mut f = PositionFusion::default();
    for i in 0..200 {
        // Readings every 10 ms with a 0.5 s hole at 1 s.
        let t = i as f64 * 0.01;
        if !(1.0..1.5).contains(&t) {
            f.odometry(t, (t * 15_000.0) as u32, 15.0, false);
        }
        f.gnss(t, 31.2 + t * 15.0 / 111_320.0, 121.4, true);
    }
    for t in [-1.0, 0.0, 0.004, 0.5, 1.2, 1.499, 1.995, 2.5] {
        let (a, p) = (f.along(t), f.at(t));
        assert_eq!(a.chainage_m, p.chainage_m, "at {t} s");
        assert_eq!(a.speed_mps, p.speed_mps, "at {t} s");
        assert_eq!(a.odometry_gap_s, f.odometry_gap_s(t), "at {t} s");
    }
    assert!((f.along(1.2).odometry_gap_s - 0.21).abs() < 1e-9);
}

#[test]
fn fusion_removes_odometer_scale_error_on_a_straight_run() {
    let mut f = PositionFusion::default();
    let scale = 1.008;
    let v = 20.0;
    let mut worst = 0.0f64;
    for i in 0..25_000 {
        let t = i as f64 * 0.01;
        let x = v * t;
        f.odometry(t, (x * scale * 1000.0).round() as u32, v * scale, false);
        if i % 10 == 0 {
            f.gnss(
                t,
                31.2,
                121.4 + x / crate::route::metres_per_degree(31.2).1,
                true,
            );
        }
        if x > 1000.0 {
            worst = worst.max((f.at(t).chainage_m - x).abs());
        }
    }
    assert!((f.scale() - scale).abs() < 1e-4, "{}", f.scale());
    assert!(worst < 0.5, "{worst}");
}

#[test]
fn with_a_track_map_positions_are_the_map_at_the_chainage_not_the_fixes() {
    use crate::route::{metres_per_degree, Route, RunStart};
    let origin = GeoPoint {
        lat: 31.2,
        lon: 121.4,
    };
    let start = RunStart {
        start_m: 500.0,
        reverse: false,
    };
    let run = RunOnRoute {
        route: Route::straight(origin, 90.0, 2000.0),
        start: Some(start),
    };
    let mut f = PositionFusion::default();
    f.set_route(run.clone());
    let (mlat, mlon) = metres_per_degree(31.2);
    let v = 20.0;
    let mut checked = 0;
    for i in 0..3000 {
        let t = i as f64 * 0.01;
        f.odometry(t, (v * t * 1000.0).round() as u32, v, false);
        if i % 10 == 0 {
            // Fixes 8 m north of the track and 5 m ahead: a biased receiver.
            let p = run.route.position(start.route_m(v * t + 5.0));
            f.gnss(t, p.lat + 8.0 / mlat, p.lon, true);
        }
        if i % 500 == 0 {
            let p = f.at(t);
            assert!(p.valid);
            let truth = run.route.position(start.route_m(v * t));
            let err = ((p.lat - truth.lat) * mlat).hypot((p.lon - truth.lon) * mlon);
            assert!(
                err < 0.05,
                "{t} s: {err} m off the map ({p:?} vs {truth:?})"
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 6);
    let (lat, lon) = f.latlon_of(100.0);
    let q = run.route.position(start.route_m(100.0));
    assert!(((lat - q.lat) * mlat).hypot((lon - q.lon) * mlon) < 1e-6);
}

#[test]
fn without_a_start_the_map_position_comes_from_the_fixes_projected_onto_it() {
    use crate::route::{metres_per_degree, Route, RunStart};
    let origin = GeoPoint {
        lat: 31.2,
        lon: 121.4,
    };
    let route = Route::straight(origin, 45.0, 3000.0);
    // The run starts at 2500 m of the route and runs back along it.
    let truth = RunStart {
        start_m: 2500.0,
        reverse: true,
    };
    let mut f = PositionFusion::default();
    f.set_route(RunOnRoute {
        route: route.clone(),
        start: None,
    });
    // This receiver's error is white (uniform ±3 m: σ 1.73 m), and the filter told so.
    f.set_gnss_model(GnssErrorModel {
        sigma_m: 1e-3,
        correlation_s: 1e-3,
        white_m: 1.73,
    });
    let (mlat, mlon) = metres_per_degree(31.2);
    let v = 20.0;
    let mut lcg = 5u64;
    let mut last_err = f64::NAN;
    for i in 0..10_000 {
        let t = i as f64 * 0.01;
        f.odometry(t, (v * t * 1000.0).round() as u32, v, false);
        if i % 10 == 0 {
            // Fixes 6 m off the line, ±3 m along it at random.
            lcg = lcg
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let along = ((lcg >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 6.0;
            let p = route.position(truth.route_m(v * t + along));
            f.gnss(t, p.lat + 6.0 / mlat, p.lon - 6.0 / mlon, true);
        }
        let p = f.at(t);
        let q = route.position(truth.route_m(v * t));
        last_err = ((p.lat - q.lat) * mlat).hypot((p.lon - q.lon) * mlon);
        if v * t < 40.0 {
            // Direction unknown yet: on the fixes (metres off).
            assert!(last_err > 2.0, "{t} s: {last_err}");
        }
    }
    assert!(last_err < 0.3, "after 2 km: {last_err} m");
    // 1000 independent fixes: σ of their mean, 1.73/√1000.
    let sigma = f.placement().unwrap().sigma_m;
    assert!((0.04..0.07).contains(&sigma), "{sigma}");
}

/// A train that runs 1 km along the map, stops, and comes back with its other end leading
/// (its chainage reference, the leading axle, now 14.8 m further back): positions after the
/// turn are on the map again, from the start the map settings gave or from the fixes.
#[test]
fn after_turning_round_positions_are_on_the_map_the_way_back() {
    use crate::route::{metres_per_degree, Route, RunStart};
    let route = Route::straight(
        GeoPoint {
            lat: 31.2,
            lon: 121.4,
        },
        30.0,
        3000.0,
    );
    let (mlat, mlon) = metres_per_degree(31.2);
    let out = RunStart {
        start_m: 200.0,
        reverse: false,
    };
    // Where the leading axle truly is at a travelled distance: out, then back from the
    // other end (it stood 14.8 m behind the old one at the turn).
    let truth = |d: f64| {
        if d <= 1000.0 {
            out.route_m(d)
        } else {
            out.route_m(1000.0 - 14.8) - (d - 1000.0)
        }
    };
    for given in [true, false] {
        let mut f = PositionFusion::default();
        f.set_route(RunOnRoute {
            route: route.clone(),
            start: given.then_some(out),
        });
        let v = 20.0;
        let mut d: f64 = 0.0;
        let mut t: f64 = 0.0;
        let mut turned = false;
        let mut errs = Vec::new();
        while d < 2000.0 {
            f.odometry(t, (d * 1000.0).round() as u32, v, false);
            if !turned && d >= 1000.0 {
                // Standstill at 1000 m, the other cab taken.
                f.turn_round(t, 14.8);
                turned = true;
            }
            if (t * 100.0).round() as i64 % 10 == 0 {
                let p = route.position(truth(d));
                f.gnss(t, p.lat, p.lon, true);
            }
            if d > 1300.0 {
                let p = f.at(t);
                let q = route.position(truth(d));
                errs.push(((p.lat - q.lat) * mlat).hypot((p.lon - q.lon) * mlon));
            }
            t += 0.01;
            d = if d < 1000.0 { v * t } else { d + v * 0.01 };
        }
        let worst = errs.iter().cloned().fold(0.0, f64::max);
        assert!(
            worst < 0.5,
            "start given {given}: {worst} m off after the turn"
        );
        assert_eq!(f.turns(), 1);
        let p = f.placement().expect("placed again");
        assert!(p.start.reverse, "{p:?}");
    }
}
