use super::*;

fn verdict(channel: u8, start_m: f64, peak_m: f64, tss: usize, p: f32, t: f64) -> Verdict {
    let mut probabilities = [(1.0 - p) / 9.0; CLASSES];
    probabilities[tss - 1] = p;
    Verdict {
        channel,
        start_m,
        end_m: start_m + 6.4,
        time_s: t,
        speed_mps: 10.0,
        sigma_m: 0.3,
        bridged: false,
        impact_power: 1.0,
        probabilities,
        impact: Spot {
            chainage_m: peak_m,
            lat: 31.2,
            lon: 121.4,
        },
        low: Spot {
            chainage_m: peak_m,
            lat: 31.2,
            lon: 121.4,
        },
        impact_extent_m: (peak_m - 0.05, peak_m + 0.05),
        low_extent_m: (peak_m - 0.05, peak_m + 0.05),
        corrugation_extent_m: None,
        impact_contrast_db: 20.0,
        low_contrast_db: 10.0,
        evidence: None,
    }
}

fn logic(min_confirmations: u32) -> AlarmLogic {
    AlarmLogic::new(
        AlarmSettings {
            min_confirmations,
            ..AlarmSettings::default()
        },
        6.4,
        "test",
        "m",
    )
}

/// One window is enough, at a sighting threshold of `min_confidence` for every class.
fn one_window_logic(min_confidence: f64) -> AlarmLogic {
    AlarmLogic::new(
        AlarmSettings {
            min_confirmations: 1,
            min_confidence: [min_confidence; CLASSES],
            ..AlarmSettings::default()
        },
        6.4,
        "t",
        "m",
    )
}

/// Feeds the windows of 4 axles (channels 0, 2, 4, 6: left rail) over 0..200 m, 6.4 m every
/// 3.2 m: `window(axle index, channel, start, time)` gives each one's verdict.
fn drive(l: &mut AlarmLogic, window: impl Fn(usize, u8, f64, f64) -> Verdict) -> Vec<Alarm> {
    let mut out = Vec::new();
    let offsets = [0.0, 2.2, 12.6, 14.8];
    let mut t = 0.0;
    for step in 0..70 {
        let front = step as f64 * 3.2;
        for (axle, off) in offsets.iter().enumerate() {
            let start = front - off;
            if start < 0.0 {
                continue;
            }
            t += 0.01;
            l.push(window(axle, 2 * axle as u8, start, t), &mut out);
        }
    }
    l.finish(&mut out);
    out
}

/// A defect seen by `seeing` axles at 100.2 m (two overlapping windows each), healthy track
/// elsewhere.
fn run(l: &mut AlarmLogic, seeing: &[u8], p: f32) -> Vec<Alarm> {
    drive(l, |axle, ch, start, t| {
        let holds = start <= 100.2 && 100.2 < start + 6.4;
        if holds && seeing.contains(&(axle as u8 + 1)) {
            verdict(ch, start, 100.2 + 0.05 * axle as f64, 2, p, t)
        } else {
            verdict(ch, start, start + 3.2, 1, 0.9, t)
        }
    })
}

#[test]
fn successive_axles_make_one_confirmed_alarm() {
    let mut l = logic(2);
    let a = run(&mut l, &[1, 2, 3, 4], 0.8);
    assert_eq!(a.len(), 1, "{a:#?}");
    assert_eq!(a[0].confirmations, 4);
    assert_eq!(a[0].axles, vec![1, 2, 3, 4]);
    assert_eq!(a[0].tss, 2);
    assert_eq!(a[0].rail, Rail::Left);
    assert!(
        (a[0].chainage_m - 100.275).abs() < 1e-9,
        "{}",
        a[0].chainage_m
    );
    assert!((a[0].confidence - 0.8).abs() < 1e-6);
    assert_eq!(l.open_candidates(), 0);
    // Its σ is where the squat lies: the window's chainage σ and the class's location σ.
    let want = 0.3f64.hypot(crate::locate::LOCATION_SIGMA_M[1]);
    assert!(
        (a[0].position_sigma_m - want).abs() < 1e-9,
        "{} vs {want}",
        a[0].position_sigma_m
    );
}

#[test]
fn an_axle_whose_wheel_masks_the_class_is_not_asked_to_confirm_it() {
    // Three confirmations asked; axle 3's wheel is a flat (squats masked on its channel).
    let flat_on_axle_3 = |classes: u16| {
        let mut l = logic(3);
        l.mask_channel(4, classes);
        l
    };
    assert!(run(&mut logic(3), &[1, 2], 0.8).is_empty(), "two of four");
    let a = run(&mut flat_on_axle_3(1 << 1), &[1, 2], 0.8);
    assert_eq!((a.len(), a[0].axles.clone()), (1, vec![1, 2]), "{a:#?}");
    // A mask of other classes (an out-of-round wheel: corrugation) changes nothing for a squat.
    assert!(run(&mut flat_on_axle_3(1 << 2), &[1, 2], 0.8).is_empty());
    // Never down to one axle: with three wheels masked, one sighting is still no alarm.
    let mut l = logic(3);
    for ch in [2, 4, 6] {
        l.mask_channel(ch, 1 << 1);
    }
    assert!(run(&mut l, &[1], 0.8).is_empty());
}

#[test]
fn one_axle_is_not_enough_unless_very_sure_and_alone_on_its_rail() {
    assert!(run(&mut logic(2), &[3], 0.8).is_empty());
    // Sure, but the other three axles passed the spot with clean windows: the wheel's.
    let mut l = logic(2);
    assert!(run(&mut l, &[3], 0.99).is_empty());
    assert_eq!(l.lone_sightings, 1);
    // Alone on its rail (the others dead): one sure window is enough.
    let mut l = logic(2);
    let mut out = Vec::new();
    l.push(verdict(4, 98.0, 100.2, 2, 0.99, 1.0), &mut out);
    l.push(verdict(4, 200.0, 203.0, 1, 0.9, 2.0), &mut out);
    l.finish(&mut out);
    assert_eq!((out.len(), out[0].confirmations), (1, 1));
    // An operator asking for one confirmation gets single-axle alarms.
    assert_eq!(run(&mut logic(1), &[3], 0.8).len(), 1);
}

/// Axle 3 alone sees a sure defect at 100.2 m; the other axles' windows over the spot are
/// `bridged` (lost samples) or the axles are `masked`.
fn lone_sighting_with(bridged: bool, masked: bool) -> Vec<Alarm> {
    let mut l = logic(2);
    if masked {
        for ch in [0, 2, 6] {
            l.mask_channel(ch, u16::MAX);
        }
    }
    let mut out = Vec::new();
    for (i, ch) in [0u8, 2, 4, 6].into_iter().enumerate() {
        let mut v = if ch == 4 {
            verdict(ch, 97.0, 100.2, 2, 0.99, 1.0 + i as f64)
        } else {
            verdict(ch, 97.0, 100.0, 1, 0.9, 1.0 + i as f64)
        };
        v.bridged = bridged && ch != 4;
        l.push(v, &mut out);
    }
    for ch in [0u8, 2, 4, 6] {
        l.push(verdict(ch, 200.0, 203.0, 1, 0.9, 10.0), &mut out);
    }
    l.finish(&mut out);
    out
}

#[test]
fn a_lone_sure_window_counts_where_the_other_axles_are_degraded_or_masked() {
    assert!(lone_sighting_with(false, false).is_empty());
    assert_eq!(lone_sighting_with(true, false).len(), 1, "others degraded");
    assert_eq!(lone_sighting_with(false, true).len(), 1, "others masked");
}

#[test]
fn a_masked_channel_makes_no_candidate_of_the_classes_its_wheel_masks() {
    let squat_bit = 1 << 1;
    for (mask, expected) in [(0u16, 1usize), (squat_bit, 0), (1 << 5, 1)] {
        let mut l = logic(1);
        l.mask_channel(4, mask);
        let mut out = Vec::new();
        l.push(verdict(4, 98.0, 100.0, 2, 0.9, 1.0), &mut out);
        l.finish(&mut out);
        assert_eq!(out.len(), expected, "mask {mask:#b}");
    }
}

#[test]
fn a_window_with_bridged_samples_alone_raises_no_impact_alarm() {
    let single = |tss: usize, bridged: bool| {
        let mut l = logic(2);
        let mut out = Vec::new();
        let mut v = verdict(0, 100.0, 102.0, tss, 0.99, 1.0);
        v.bridged = bridged;
        l.push(v, &mut out);
        l.finish(&mut out);
        out.len()
    };
    assert_eq!(single(2, false), 1, "a whole window that sure is enough");
    assert_eq!(single(2, true), 0, "a bridged gap alters the impact band");
    assert_eq!(single(7, true), 1, "a fastener defect shows at 30-60 Hz");
    assert_eq!(single(6, true), 1, "a weld shows at 30-60 Hz");
}

#[test]
fn a_surer_bridged_window_does_not_hide_a_whole_one_that_is_sure_enough() {
    for bridged_first in [false, true] {
        let mut l = logic(2);
        let mut out = Vec::new();
        let whole = verdict(0, 100.0, 102.0, 2, 0.97, 1.0);
        let mut bridged = verdict(0, 100.1, 102.1, 2, 0.99, 1.1);
        bridged.bridged = true;
        let (a, b) = if bridged_first {
            (bridged, whole)
        } else {
            (whole, bridged)
        };
        l.push(a, &mut out);
        l.push(b, &mut out);
        l.finish(&mut out);
        assert_eq!(out.len(), 1, "bridged first: {bridged_first}");
        assert_eq!(out[0].confirmations, 1);
    }
}

#[test]
fn the_echo_of_an_impact_on_the_other_rail_raises_no_alarm() {
    // Axle by axle, both rails' windows at one place: the left one loud (the impact), the
    // right one 15x quieter (its echo through the wheelset) or nearly as loud (a defect on
    // both rails).
    let both = |right_power: f64| {
        let mut l = logic(2);
        let mut out = Vec::new();
        for axle in 0..4u8 {
            let t = 1.0 + axle as f64;
            let mut left = verdict(2 * axle, 100.0, 102.0, 4, 0.9, t);
            left.impact_power = 15.0;
            let mut right = verdict(2 * axle + 1, 100.0, 102.02, 2, 0.9, t);
            right.impact_power = right_power;
            l.push(left, &mut out);
            l.push(right, &mut out);
        }
        l.finish(&mut out);
        let rails: Vec<Rail> = out.iter().map(|a| a.rail).collect();
        (rails, l.echoes)
    };
    assert_eq!(both(1.0), (vec![Rail::Left], 1));
    let (rails, echoes) = both(5.0);
    assert_eq!((rails.len(), echoes), (2, 0), "{rails:?}");
}

#[test]
fn alarms_close_once_the_last_axle_has_passed() {
    let mut l = logic(2);
    let mut out = Vec::new();
    for axle in 0..4u8 {
        l.push(
            verdict(2 * axle, 98.0, 100.0, 4, 0.9, 1.0 + axle as f64),
            &mut out,
        );
    }
    assert!(out.is_empty() && l.open_candidates() == 1);
    // Left-rail channels move on; a right-rail window changes nothing.
    l.push(verdict(1, 200.0, 203.0, 1, 0.9, 5.0), &mut out);
    assert!(out.is_empty());
    for axle in 0..4u8 {
        l.push(verdict(2 * axle, 120.0, 123.0, 1, 0.9, 6.0), &mut out);
    }
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].tss, 4);
}

#[test]
fn defects_on_other_rails_or_further_apart_stay_apart() {
    let mut l = logic(1);
    let mut out = Vec::new();
    l.push(verdict(0, 98.0, 100.0, 2, 0.9, 1.0), &mut out);
    l.push(verdict(1, 98.0, 100.0, 2, 0.9, 1.0), &mut out);
    l.push(verdict(2, 98.0, 101.5, 2, 0.9, 1.1), &mut out);
    l.finish(&mut out);
    assert_eq!(out.len(), 3);
}

#[test]
fn below_threshold_is_no_sighting() {
    let mut l = one_window_logic(0.95);
    let mut out = Vec::new();
    // The defect classes together 0.9: below the threshold, however the 0.9 is shared.
    let mut v = verdict(0, 98.0, 100.0, 2, 0.9, 1.0);
    v.probabilities = [0.1, 0.9, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    l.push(v, &mut out);
    l.finish(&mut out);
    assert!(out.is_empty());
}

/// A strong impact the model splits between healthy (0.43) and a squat (0.39): the defect
/// classes together pass the threshold (0.57 ≥ 0.5), so it is a sighting of its likeliest
/// defect class, with that class's probability.
#[test]
fn a_window_split_between_healthy_and_a_defect_is_a_sighting_of_that_defect() {
    let mut l = one_window_logic(0.5);
    let mut out = Vec::new();
    let mut v = verdict(0, 98.0, 100.0, 2, 0.39, 1.0);
    v.probabilities = [0.43, 0.39, 0.01, 0.06, 0.03, 0.02, 0.02, 0.01, 0.02, 0.01];
    l.push(v, &mut out);
    l.finish(&mut out);
    assert_eq!(out.len(), 1, "{out:?}");
    assert_eq!(out[0].tss, 2);
    assert!(
        (out[0].confidence - 0.39).abs() < 1e-6,
        "{}",
        out[0].confidence
    );

    // Not so a fastener defect: what healthy track varies in must beat healthy track itself.
    let mut l = one_window_logic(0.3);
    let mut out = Vec::new();
    let mut v = verdict(0, 98.0, 100.0, 7, 0.39, 1.0);
    v.probabilities = [0.43, 0.02, 0.01, 0.06, 0.03, 0.02, 0.39, 0.01, 0.02, 0.01];
    l.push(v, &mut out);
    l.finish(&mut out);
    assert!(out.is_empty(), "{out:?}");
}

/// Four axles on the left rail over 0..300 m; `seeing` axles see a squat at 40.2 m; the
/// wheels of `defective` axles are found defective (squats masked) when the train is at
/// 130 m. Returns the alarms with the time each came out.
fn near_the_start(hold: bool, seeing: &[u8], defective: &[u8]) -> (Vec<(Alarm, f64)>, u64) {
    let mut l = logic(2);
    if hold {
        l.hold_until_wheels_judged(crate::wheel::JUDGED_AFTER_M);
    }
    let (mut out, mut timed) = (Vec::new(), Vec::new());
    let offsets = [0.0, 2.2, 12.6, 14.8];
    let mut t = 0.0;
    for step in 0..100 {
        let front = step as f64 * 3.2;
        if (front - 130.0).abs() < 1.6 {
            for &a in defective {
                l.mask_channel(2 * (a - 1), 1 << 1);
            }
        }
        for (axle, off) in offsets.iter().enumerate() {
            let start = front - off;
            if start < 0.0 {
                continue;
            }
            t += 0.01;
            let holds = start <= 40.2 && 40.2 < start + 6.4;
            let v = if holds && seeing.contains(&(axle as u8 + 1)) {
                verdict(2 * axle as u8, start, 40.2, 2, 0.9, t)
            } else {
                verdict(2 * axle as u8, start, start + 3.2, 1, 0.9, t)
            };
            l.push(v, &mut out);
            timed.extend(out.drain(..).map(|a| (a, front)));
        }
    }
    l.finish(&mut out);
    timed.extend(out.drain(..).map(|a| (a, f64::INFINITY)));
    (timed, l.wheel_sightings)
}

#[test]
fn defects_near_the_start_wait_for_the_wheels_to_be_judged() {
    // A flat on axle 3 and its echo on axle 4, before the monitor's verdict: without the
    // hold, a confirmed squat alarm; with it, the masks remove both sightings.
    let (a, _) = near_the_start(false, &[3, 4], &[3, 4]);
    assert_eq!(a.len(), 1, "{a:#?}");
    assert!(a[0].1 < 130.0, "out before the verdict, at {}", a[0].1);
    let (a, wheel) = near_the_start(true, &[3, 4], &[3, 4]);
    assert!(a.is_empty(), "{a:#?}");
    assert_eq!(wheel, 1);
    // Sound wheels: the same defect is an alarm, once every channel passed 128 m.
    let (a, wheel) = near_the_start(true, &[3, 4], &[]);
    assert_eq!((a.len(), wheel), (1, 0), "{a:#?}");
    let front = a[0].1;
    assert!((128.0..150.0).contains(&front), "released at {front}");
    // A track defect under every axle stays one, without the defective wheel's sighting.
    let (a, _) = near_the_start(true, &[1, 2, 3, 4], &[3]);
    assert_eq!(a.len(), 1, "{a:#?}");
    assert_eq!(a[0].0.axles, vec![1, 2, 4]);
}

#[test]
fn a_channel_gone_silent_holds_nothing_up() {
    let mut l = logic(1);
    l.hold_until_wheels_judged(crate::wheel::JUDGED_AFTER_M);
    let mut out = Vec::new();
    // Channel 3 (right rail) reports once and falls silent; channel 0 sees a defect,
    // passes it (it closes) and goes on past the hold distance.
    l.push(verdict(3, 0.0, 3.0, 1, 0.9, 0.0), &mut out);
    l.push(verdict(0, 10.0, 12.0, 2, 0.9, 1.0), &mut out);
    for i in 0..10 {
        l.push(
            verdict(0, 20.0 + 12.0 * i as f64, 22.0, 1, 0.9, 2.0 + i as f64),
            &mut out,
        );
    }
    assert_eq!(l.open_candidates(), 0);
    assert!(out.is_empty(), "held while channel 3 may still report");
    l.push(verdict(0, 140.0, 142.0, 1, 0.9, 25.0), &mut out);
    assert!(
        out.is_empty(),
        "channel 3 silent for less than {STALE_AFTER_S} s"
    );
    l.push(
        verdict(0, 143.0, 145.0, 1, 0.9, 1.0 + STALE_AFTER_S),
        &mut out,
    );
    assert_eq!(
        out.len(),
        1,
        "released once channel 3 is silent for {STALE_AFTER_S} s"
    );
}

#[test]
fn a_silent_axle_does_not_hold_alarms_forever() {
    let mut l = logic(1);
    let mut out = Vec::new();
    l.push(verdict(0, 98.0, 100.0, 2, 0.9, 1.0), &mut out);
    // Channel 2 reported once, long ago, then went silent.
    l.push(verdict(2, 50.0, 53.0, 1, 0.9, 1.0), &mut out);
    l.push(verdict(0, 300.0, 303.0, 1, 0.9, 40.0), &mut out);
    assert_eq!(out.len(), 1);
}

#[test]
fn welds_and_fasteners_are_located_in_their_band_impacts_in_theirs() {
    let mut v = verdict(0, 100.0, 103.0, 6, 0.9, 1.0);
    v.low.chainage_m = 104.5;
    assert_eq!(v.spot(5).chainage_m, 104.5, "TSS6 weld");
    assert_eq!(v.spot(6).chainage_m, 104.5, "TSS7 fastener");
    for k in [1, 2, 3, 4, 7, 8, 9] {
        assert_eq!(v.spot(k).chainage_m, 103.0, "TSS{}", k + 1);
    }
    // And the alarm is where the class says.
    let mut l = logic(1);
    let mut out = Vec::new();
    l.push(v, &mut out);
    l.finish(&mut out);
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].chainage_m, 104.5);
}

#[test]
fn corrugation_carries_its_extent_over_an_axles_windows_and_the_axles() {
    // 3 m of corrugation from 100.0 m on the left rail: each window over it sees the part it
    // holds (axle a's edges off by 0.1·a m), and the bogie partner's pass 2.2 m away — the
    // leading axles (1, 3) past the end, the trailing ones before the start; a squat
    // elsewhere is a point.
    let (from, to) = (100.0, 103.0);
    let out = drive(&mut logic(2), |axle, ch, start, t| {
        let end = start + 6.4;
        let skew = 0.1 * axle as f64;
        let (from, to) = if axle % 2 == 0 {
            (from, to + 2.2)
        } else {
            (from - 2.2, to)
        };
        if start < to && from < end {
            let mut v = verdict(ch, start, 101.5, 3, 0.9, t);
            v.corrugation_extent_m = Some((from.max(start) + skew, to.min(end) + skew));
            v
        } else if start <= 150.0 && 150.0 < end {
            verdict(ch, start, 150.0, 2, 0.9, t)
        } else {
            verdict(ch, start, start + 3.2, 1, 0.9, t)
        }
    });
    assert_eq!(out.len(), 2, "{out:#?}");
    let c = out.iter().find(|a| a.tss == 3).unwrap();
    let (f, e) = (c.from_m.unwrap(), c.to_m.unwrap());
    // Of the four axles' unions the starts 97.9, 98.1, 100.0, 100.2 and the ends 103.1,
    // 103.3, 105.2, 105.4: where both halves agree, the upper median of the starts and the
    // lower median of the ends (the plain medians would be 1.1 m long at each end).
    assert!(
        (f - 100.0).abs() < 1e-9 && (e - 103.3).abs() < 1e-9,
        "{f} {e}"
    );
    // Its place is the middle of that, not where its windows were loudest (101.5 m).
    assert!((c.chainage_m - 101.65).abs() < 1e-9, "{}", c.chainage_m);
    let squat = out.iter().find(|a| a.tss == 2).unwrap();
    assert_eq!((squat.from_m, squat.to_m), (None, None));
}

#[test]
fn a_fastener_run_placed_apart_by_an_axles_two_windows_is_one_alarm_between() {
    // Loose fasteners over 100.0–101.2 m: of an axle's two windows over them, the one centred
    // before them puts them 1.9 m before the middle, the one after 1.9 m after (each at the
    // loudest part of what it holds), further apart than the merge radius.
    let (from, to, mid) = (100.0, 101.2, 100.6);
    let out = drive(&mut logic(3), |_, ch, start, t| {
        let end = start + 6.4;
        if start <= mid && mid < end {
            let at = if start + 3.2 < mid {
                mid - 1.9
            } else {
                mid + 1.9
            };
            let mut v = verdict(ch, start, 150.0, 7, 0.9, t);
            v.low.chainage_m = at;
            v.low_extent_m = (at - 0.5, at + 0.5);
            v
        } else {
            verdict(ch, start, start + 3.2, 1, 0.9, t)
        }
    });
    assert_eq!(out.len(), 1, "{out:#?}");
    let a = &out[0];
    assert_eq!((a.tss, a.axles.clone()), (7, vec![1, 2, 3, 4]));
    // Three axles' windows straddle the run (their means at the middle), the second axle's
    // both lie after it: the median over the axles is in the run.
    assert!(
        from <= a.chainage_m && a.chainage_m <= to,
        "{}",
        a.chainage_m
    );
    assert!(a.from_m.unwrap() < from && a.to_m.unwrap() > to, "{a:?}");
}
