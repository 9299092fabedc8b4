use super::*;

/// Windows of 6.4 m every 3.2 m for every axle and side over [0, length_m), as the pipeline
/// hands them over: the leading axle's chainage minus each axle's distance behind it (metro
/// B), with `flags(side, axle, at_m)`, none where `skip(side, at_m)`.
fn run(
    c: &mut Coverage,
    length_m: f64,
    flags: impl Fn(u8, u8, f64) -> WindowFlags,
    skip: impl Fn(u8, f64) -> bool,
) {
    let behind_m = [0.0, 2.2, 12.6, 14.8];
    let mut k = 0;
    loop {
        let lead = k as f64 * 3.2;
        if lead > length_m + 15.0 {
            break;
        }
        for (axle, b) in behind_m.iter().enumerate() {
            for side in 0..2 {
                let start = lead - b;
                if start < 0.0 || start + 6.4 > length_m || skip(side, start) {
                    continue;
                }
                let ch = 2 * axle as u8 + side;
                c.window(
                    ch,
                    start,
                    start + 6.4,
                    &flags(side, axle as u8, start),
                    lead,
                );
            }
        }
        k += 1;
    }
}

fn clean(_: u8, _: u8, _: f64) -> WindowFlags {
    WindowFlags::default()
}

fn states(stretches: &[Stretch], rail: Rail) -> Vec<(Inspection, f64, f64)> {
    stretches
        .iter()
        .filter(|s| s.rail == rail)
        .map(|s| (s.state, s.from_m, s.to_m))
        .collect()
}

#[test]
fn clean_windows_inspect_the_whole_run_in_stretches_of_at_most_a_kilometre() {
    let mut c = Coverage::new("run");
    run(&mut c, 2500.0, clean, |_, _| false);
    let mut got = c.take(false);
    c.finish(0.0);
    got.extend(c.take(false));
    for rail in [Rail::Left, Rail::Right] {
        assert_eq!(
            states(&got, rail),
            [
                (Inspection::Inspected, 0.0, 1000.0),
                (Inspection::Inspected, 1000.0, 2000.0),
                // The last window ends at 2499.2 m.
                (Inspection::Inspected, 2000.0, 2499.0)
            ],
            "{rail:?}"
        );
    }
    // Stretches came out as the run went, not only at its end.
    let ids: std::collections::BTreeSet<&str> = got.iter().map(|s| s.id.as_str()).collect();
    assert_eq!(ids.len(), got.len());
}

#[test]
fn what_no_axle_classified_is_named_by_why() {
    let mut c = Coverage::new("run");
    // Left: nothing at all from 100 to 130 m (a silent side), too slow from 300 to 350 m on
    // every axle, degraded from 500 to 540 m on axle 1 only (the others inspect it).
    run(
        &mut c,
        700.0,
        |side, axle, at| WindowFlags {
            low_speed: (300.0..350.0).contains(&at),
            degraded: side == 0 && axle == 0 && (500.0..540.0).contains(&at),
            ..WindowFlags::default()
        },
        |side, at| side == 0 && (95.0..130.0).contains(&at),
    );
    c.finish(0.0);
    let got = c.take(false);
    let left: Vec<(Inspection, f64, f64)> = states(&got, Rail::Left);
    let kinds: Vec<Inspection> = left.iter().map(|s| s.0).collect();
    assert_eq!(
        kinds,
        [
            Inspection::Inspected,
            Inspection::NoData,
            Inspection::Inspected,
            Inspection::TooSlow,
            Inspection::Inspected
        ],
        "{left:?}"
    );
    let (_, from, to) = left[1];
    assert!(
        (100.0..=102.0).contains(&from) && (129.0..=131.0).contains(&to),
        "{left:?}"
    );
    let (_, from, to) = left[3];
    assert!(
        (305.0..=307.0).contains(&from) && (349.0..=351.0).contains(&to),
        "{left:?}"
    );
    // Right: too slow where the left was, inspected elsewhere.
    assert_eq!(states(&got, Rail::Right).len(), 3);
}

#[test]
fn with_the_b_end_leading_the_car_sides_swap_rails() {
    let mut c = Coverage::new("run");
    run(&mut c, 200.0, clean, |side, at| side == 0 && at > 100.0);
    c.finish(0.0);
    let got = c.take(true);
    // The car's left side ran on the right rail of the direction of travel; where its
    // sensors fell silent for good, that rail has no data to the run's end.
    assert_eq!(states(&got, Rail::Left).len(), 1);
    let right = states(&got, Rail::Right);
    assert_eq!(
        right.iter().map(|s| s.0).collect::<Vec<_>>(),
        [Inspection::Inspected, Inspection::NoData]
    );
    assert!(
        (100.0..110.0).contains(&right[0].2) && right[1].2 == 200.0,
        "{right:?}"
    );
}
