//! A track over time: one track file run over by many passes, its defects growing between
//! them and repaired from a date on.
//!
//! The track (`[track]` with its own `seed`, `[[defect]]`, `[[growth]]`, `[[repair]]`) may
//! live in a file of its own that a pass names with `track_file`; the pass holds the run
//! (`seed`, `date`, `[vehicle]`, `[[speed]]`, `[[wheel]]`, `[sensor]`). Growth and repairs are
//! applied when the scenario is read, so the simulation and the truth see the defect as it
//! is on the pass's date.

use super::{DefectSpec, RailSide, Scenario, ScenarioError};
use serde::Deserialize;

/// The keys a track file holds; a pass that names one holds none of them.
const TRACK_KEYS: [&str; 4] = ["track", "defect", "growth", "repair"];

/// Seconds in a mean Gregorian month.
const MONTH_S: f64 = 365.2425 / 12.0 * 86_400.0;

/// How a defect deepens from `track.surveyed` on: `depth_mm` of a squat, corrugation or
/// joint dip, `squat_depth_mm` of a joint squat.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GrowthSpec {
    /// The defect's `at_m`.
    pub at_m: f64,
    /// The defect's `rail`.
    pub rail: RailSide,
    /// Depth gained per month (negative: the defect was deeper before the survey, and a pass
    /// before it formed does not see it).
    pub depth_mm_per_month: f64,
}

/// A defect removed (ground, replaced, re-tightened) from `date` on.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RepairSpec {
    /// The defect's `at_m`.
    pub at_m: f64,
    /// The defect's `rail`.
    pub rail: RailSide,
    /// From when (RFC 3339 or `YYYY-MM-DD`): passes on or after it do not see the defect.
    pub date: String,
}

fn parse_table(text: &str, origin: &str) -> Result<toml::Table, ScenarioError> {
    text.parse::<toml::Table>()
        .map_err(|e| ScenarioError::Parse {
            origin: origin.to_string(),
            message: e.to_string().trim_end().to_string(),
        })
}

fn invalid(origin: &str, field: &str, value: impl ToString, reason: &str) -> ScenarioError {
    ScenarioError::Invalid {
        origin: origin.to_string(),
        field: field.to_string(),
        value: value.to_string(),
        reason: reason.to_string(),
    }
}

/// The `track_file` a scenario names, if any.
pub(super) fn track_file_of(text: &str, origin: &str) -> Result<Option<String>, ScenarioError> {
    match parse_table(text, origin)?.get("track_file") {
        None => Ok(None),
        Some(toml::Value::String(p)) => Ok(Some(p.clone())),
        Some(v) => Err(invalid(
            origin,
            "track_file",
            v,
            "must be a path (a string)",
        )),
    }
}

/// The pass `text` with the track of `track_text` in it, as one scenario table.
pub(super) fn with_track(
    text: &str,
    origin: &str,
    track_text: &str,
    track_origin: &str,
) -> Result<toml::Table, ScenarioError> {
    let mut pass = parse_table(text, origin)?;
    pass.remove("track_file");
    for key in TRACK_KEYS {
        if pass.contains_key(key) {
            return Err(invalid(
                origin,
                key,
                "…",
                "the track comes from track_file: a pass holds only the run",
            ));
        }
    }
    for (key, value) in parse_table(track_text, track_origin)? {
        if !TRACK_KEYS.contains(&key.as_str()) {
            return Err(invalid(
                track_origin,
                &key,
                value,
                "a track file holds only [track], [[defect]], [[growth]] and [[repair]]",
            ));
        }
        pass.insert(key, value);
    }
    Ok(pass)
}

fn date_s(origin: &str, field: &str, text: &str) -> Result<f64, ScenarioError> {
    axlewatch_wire::utc::unix_s(text)
        .filter(|s| *s >= 0.0)
        .ok_or_else(|| {
            invalid(
                origin,
                field,
                format!("{text:?}"),
                "expected RFC 3339 (2027-03-01T08:30:00Z) or a day (2027-03-01), from 1970 on",
            )
        })
}

/// The defect at `at_m` on `rail`, named `field` in errors.
fn defect_at(
    defects: &[DefectSpec],
    at_m: f64,
    rail: RailSide,
    origin: &str,
    field: &str,
) -> Result<usize, ScenarioError> {
    defects
        .iter()
        .position(|d| (d.at_m() - at_m).abs() < 1e-3 && d.rail() == rail)
        .ok_or_else(|| {
            invalid(
                origin,
                field,
                at_m,
                &format!(
                    "no [[defect]] at this at_m on the {} rail",
                    match rail {
                        RailSide::Left => "left",
                        RailSide::Right => "right",
                        RailSide::Both => "both",
                    }
                ),
            )
        })
}

/// Applies growth and repairs at the scenario's date; checks the dates.
pub(super) fn apply(s: &mut Scenario, origin: &str) -> Result<(), ScenarioError> {
    let date = s
        .date
        .as_deref()
        .map(|d| date_s(origin, "date", d))
        .transpose()?;
    let surveyed = s
        .track
        .surveyed
        .as_deref()
        .map(|d| date_s(origin, "track.surveyed", d))
        .transpose()?;
    let mut gone = vec![false; s.defect.len()];
    for (i, g) in s.growth.iter().enumerate() {
        let field = format!("growth[{i}].at_m");
        let k = defect_at(&s.defect, g.at_m, g.rail, origin, &field)?;
        if !g.depth_mm_per_month.is_finite() {
            return Err(invalid(
                origin,
                &format!("growth[{i}].depth_mm_per_month"),
                g.depth_mm_per_month,
                "must be a number",
            ));
        }
        let Some(surveyed) = surveyed else {
            return Err(invalid(
                origin,
                "track.surveyed",
                "(none)",
                "a [[growth]] needs the day the sizes were measured",
            ));
        };
        // Without a date the pass is the survey.
        let months = date.map_or(0.0, |d| (d - surveyed) / MONTH_S);
        let kind = s.defect[k].kind().name();
        let depth = s.defect[k].growing_depth_mut().ok_or_else(|| {
            invalid(
                origin,
                &field,
                g.at_m,
                &format!("a {kind} does not grow (squats, corrugation, joints, joint squats do)"),
            )
        })?;
        *depth += g.depth_mm_per_month * months;
        if *depth <= 0.0 {
            gone[k] = true;
        }
    }
    for (i, r) in s.repair.iter().enumerate() {
        let k = defect_at(
            &s.defect,
            r.at_m,
            r.rail,
            origin,
            &format!("repair[{i}].at_m"),
        )?;
        let repaired = date_s(origin, &format!("repair[{i}].date"), &r.date)?;
        if date.is_some_and(|d| d >= repaired) {
            gone[k] = true;
        }
    }
    let mut k = 0;
    s.defect.retain(|_| {
        k += 1;
        !gone[k - 1]
    });
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    const TRACK: &str = "[track]\nlength_m = 400.0\nseed = 77\nsurveyed = \"2027-01-01\"\n\
        [[defect]]\nkind = \"squat\"\nat_m = 100.0\nrail = \"left\"\ndepth_mm = 0.2\n\
        [[defect]]\nkind = \"joint\"\nat_m = 200.0\nrail = \"right\"\n\
        [[defect]]\nkind = \"weld\"\nat_m = 300.0\nrail = \"left\"\nheight_mm = -1.0\n\
        [[growth]]\nat_m = 100.0\nrail = \"left\"\ndepth_mm_per_month = 0.05\n\
        [[repair]]\nat_m = 200.0\nrail = \"right\"\ndate = \"2027-03-15\"\n";

    fn pass(dir: &Path, name: &str, seed: u64, date: &str) -> Scenario {
        std::fs::write(dir.join("line.toml"), TRACK).unwrap();
        let p = dir.join(name);
        std::fs::write(
            &p,
            format!(
                "track_file = \"line.toml\"\nseed = {seed}\ndate = \"{date}\"\n\
                 [vehicle]\npreset = \"metro-b\"\n[[speed]]\nat_m = 0.0\nmps = 15.0\n"
            ),
        )
        .unwrap();
        Scenario::from_file(&p).unwrap()
    }

    fn squat_depth(s: &Scenario) -> Option<f64> {
        s.defect.iter().find_map(|d| match d {
            DefectSpec::Squat { depth_mm, .. } => Some(*depth_mm),
            _ => None,
        })
    }

    #[test]
    fn passes_of_one_track_file_see_its_defects_grown_and_repaired_at_their_dates() {
        let dir = tempfile::tempdir().unwrap();
        let jan = pass(dir.path(), "jan.toml", 1, "2027-01-01");
        let apr = pass(dir.path(), "apr.toml", 2, "2027-04-02T10:00:00Z");
        // The same track, whatever the run's seed.
        assert_eq!((jan.track_seed(), apr.track_seed()), (77, 77));
        assert_ne!(jan.seed, apr.seed);
        assert_eq!(jan.defect.len(), 3);
        assert!((squat_depth(&jan).unwrap() - 0.2).abs() < 1e-12);
        // Three months on: 0.05 mm a month deeper; the joint repaired in March is gone.
        let grown = squat_depth(&apr).unwrap();
        assert!((grown - 0.35).abs() < 0.002, "{grown}");
        assert_eq!(apr.defect.len(), 2);
        assert!(!apr
            .defect
            .iter()
            .any(|d| matches!(d, DefectSpec::Joint { .. })));
        assert_eq!(
            apr.start_unix_s(),
            axlewatch_wire::utc::unix_s("2027-04-02T10:00:00Z").unwrap() as u64
        );
        // Before the survey, a squat that grows 0.05 mm a month had not formed 5 months earlier.
        let aug = pass(dir.path(), "aug.toml", 3, "2026-08-01");
        assert!(squat_depth(&aug).is_none());
    }

    /// The left leading wheel's contact force over the first metres of a pass.
    fn contact_forces(track_seed: u64, run_seed: u64) -> Vec<f64> {
        let s = Scenario::from_toml_str(
            &format!(
                "seed = {run_seed}\nspeed_jitter = 0.0\n[vehicle]\npreset = \"metro-b\"\n\
                 [track]\nlength_m = 60.0\nirregularity = \"fair\"\nseed = {track_seed}\n\
                 [[speed]]\nat_m = 0.0\nmps = 15.0\n"
            ),
            "<pass>",
        )
        .unwrap();
        let mut sim = crate::sim::Simulation::new(&s, &crate::sim::SimOptions::default());
        (0..20_000)
            .map_while(|_| sim.next_sample().map(|_| sim.contact_force_n(0, 0)))
            .collect()
    }

    #[test]
    fn passes_with_their_own_seeds_run_over_the_same_rails() {
        let (a, b, other) = (
            contact_forces(7, 1),
            contact_forces(7, 2),
            contact_forces(8, 1),
        );
        assert_eq!(a.len(), 20_000);
        assert_eq!(a, b, "the track's irregularity is the track seed's alone");
        assert_ne!(a, other);
    }

    #[test]
    fn a_track_file_and_its_passes_are_refused_naming_what_is_wrong() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let run = "seed = 1\n[vehicle]\npreset = \"metro-b\"\n[[speed]]\nat_m = 0.0\nmps = 15.0\n";
        // A pass: top-level keys before the run's tables, tables after them.
        let pass = |top: &str, tables: &str| format!("track_file = \"t.toml\"\n{top}{run}{tables}");
        let refused = |track: &str, pass: String, needles: &[&str]| {
            std::fs::write(d.join("t.toml"), track).unwrap();
            std::fs::write(d.join("p.toml"), pass).unwrap();
            let e = Scenario::from_file(&d.join("p.toml"))
                .unwrap_err()
                .to_string();
            for n in needles {
                assert!(e.contains(n), "{n:?} not in: {e}");
            }
        };
        let grow = TRACK.replace(
            "at_m = 100.0\nrail = \"left\"\ndepth_mm_per",
            "at_m = 101.0\nrail = \"left\"\ndepth_mm_per",
        );
        refused(
            &grow,
            pass("", ""),
            &["growth[0].at_m", "101", "no [[defect]]", "t.toml"],
        );
        refused(
            &TRACK.replace("surveyed = \"2027-01-01\"\n", ""),
            pass("date = \"2027-02-01\"\n", ""),
            &["track.surveyed", "needs the day"],
        );
        refused(
            TRACK,
            pass("date = \"yesterday\"\n", ""),
            &["date", "yesterday", "RFC 3339"],
        );
        refused(
            &format!("{TRACK}[vehicle]\npreset = \"metro-b\"\n"),
            pass("", ""),
            &["vehicle", "a track file holds only"],
        );
        refused(
            &TRACK.replace(
                "[[growth]]\nat_m = 100.0\nrail = \"left\"",
                "[[growth]]\nat_m = 300.0\nrail = \"left\"",
            ),
            pass("", ""),
            &["growth[0].at_m", "a weld does not grow"],
        );
        refused(
            TRACK,
            pass(
                "",
                "[[defect]]\nkind = \"squat\"\nat_m = 5.0\nrail = \"left\"\n",
            ),
            &["defect", "a pass holds only the run"],
        );
    }
}
