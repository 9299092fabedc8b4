//! What the run inspected: per rail, the stretches some axle's window classified, and for the
//! others why not — too slow, degraded (samples lost), no position, or no window at all
//! (a silent sensor, windows dropped). "No defect" holds only where a rail was inspected;
//! a report shows the rest as not inspected.
//!
//! The rail is cut into cells of [`CELL_M`]; a cell takes the best of the windows that cover
//! its centre (any axle of that side). A cell is final once every axle has passed it
//! ([`SETTLE_M`] behind the side's furthest window), and final cells of one state make one
//! [`Stretch`], closed at a change of state, every [`MAX_STRETCH_M`], at a turn and at the end
//! of the run — so the journal holds a run's coverage as it goes, a power cut losing at most
//! the last kilometre.

use crate::alarm::Rail;
use crate::window::WindowFlags;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Resolution, m.
pub const CELL_M: f64 = 1.0;
/// A cell is final this far behind the furthest window end of its side: past the last axle
/// (14.8 m behind the first on a metro B car) and a window.
pub const SETTLE_M: f64 = 40.0;
/// The longest stretch written at once, m.
pub const MAX_STRETCH_M: f64 = 1000.0;

/// How a stretch of rail fared.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Inspection {
    /// No window of any axle covered it: a sensor silent, windows dropped.
    NoData,
    /// Windows without a valid position.
    NoPosition,
    /// Windows with too many samples lost.
    Degraded,
    /// Windows below the minimum speed (`features.min_speed_mps`).
    TooSlow,
    /// Classified: an alarm would have been raised here.
    Inspected,
}

impl Inspection {
    /// As written in the records.
    pub fn name(self) -> &'static str {
        match self {
            Inspection::NoData => "no_data",
            Inspection::NoPosition => "no_position",
            Inspection::Degraded => "degraded",
            Inspection::TooSlow => "too_slow",
            Inspection::Inspected => "inspected",
        }
    }

    /// What a window with these flags did for the rail it ran on.
    fn of(flags: &WindowFlags) -> Inspection {
        if flags.usable() {
            Inspection::Inspected
        } else if flags.low_speed {
            Inspection::TooSlow
        } else if flags.degraded {
            Inspection::Degraded
        } else {
            Inspection::NoPosition
        }
    }
}

/// A stretch of one rail and how it was inspected: the coverage record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Stretch {
    /// Unique and deterministic for a source.
    pub id: String,
    /// When it was closed, Unix seconds.
    pub time_s: f64,
    /// The rail in the direction of travel.
    pub rail: Rail,
    /// Along the run, m.
    pub from_m: f64,
    /// Along the run, m (> `from_m`).
    pub to_m: f64,
    /// What happened there.
    pub state: Inspection,
    /// With a track map: where `from_m` lies along the map.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub route_from_m: Option<f64>,
    /// With a track map: where `to_m` lies along the map (below `route_from_m` on a run
    /// against the map's direction).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub route_to_m: Option<f64>,
    /// With a track map: the rail in the map's direction.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub route_rail: Option<Rail>,
    /// With a map that gives `km_at_start`: the kilometres at `route_from_m` and `route_to_m`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub km_from: Option<f64>,
    /// See `km_from`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub km_to: Option<f64>,
    /// With a map that names it: the railway line (as a track alarm's `line`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub line: Option<String>,
    /// With a map that names it: the track of that line.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track: Option<String>,
}

impl Stretch {
    /// Its length, m.
    pub fn length_m(&self) -> f64 {
        self.to_m - self.from_m
    }
}

/// One side of the car: its cells not yet final, and the stretch they are adding to.
#[derive(Debug, Default)]
struct Side {
    /// Index of `cells[0]` (cell k spans [k, k + 1) × CELL_M).
    first: i64,
    /// Best state per cell from `first` on; `None` where no window covered it yet.
    cells: VecDeque<Option<Inspection>>,
    /// The open stretch: (first cell, state, cells).
    open: Option<(i64, Inspection, i64)>,
}

/// The coverage of one run, by the car's sides (channel % 2).
#[derive(Debug)]
pub struct Coverage {
    source: String,
    sides: [Side; 2],
    /// The furthest window end of either side: how far the car has come, m. `None` before
    /// the first window.
    furthest_m: Option<f64>,
    closed: Vec<(usize, i64, Inspection, i64, f64)>,
}

impl Coverage {
    /// For a run whose ids start with `source`.
    pub fn new(source: &str) -> Coverage {
        Coverage {
            source: source.to_string(),
            sides: Default::default(),
            furthest_m: None,
            closed: Vec::new(),
        }
    }

    /// A window of `channel` over `[start_m, end_m]` (run chainage) with these flags, seen
    /// at host time `time_s`.
    pub fn window(
        &mut self,
        channel: u8,
        start_m: f64,
        end_m: f64,
        flags: &WindowFlags,
        time_s: f64,
    ) {
        let side = usize::from(channel % 2);
        let state = Inspection::of(flags);
        // Cells whose centre the window covers.
        let (a, b) = (
            (start_m / CELL_M - 0.5).ceil() as i64,
            (end_m / CELL_M - 0.5).floor() as i64,
        );
        if b < a {
            return;
        }
        // Both sides start where the run's first window does: a side with no window
        // there has no data there.
        if self.furthest_m.is_none() {
            for s in &mut self.sides {
                s.first = a;
            }
        }
        let furthest_m = self.furthest_m.map_or(end_m, |f| f.max(end_m));
        self.furthest_m = Some(furthest_m);
        let s = &mut self.sides[side];
        // A window behind what is final already (a late one) adds nothing.
        for k in a.max(s.first)..=b {
            let i = (k - s.first) as usize;
            if s.cells.len() <= i {
                s.cells.resize(i + 1, None);
            }
            let c = &mut s.cells[i];
            *c = Some(c.map_or(state, |old| old.max(state)));
        }
        let settled = ((furthest_m - SETTLE_M) / CELL_M).floor() as i64;
        for side in 0..2 {
            self.settle(side, settled, time_s);
        }
    }

    /// Makes the cells of `side` before cell `upto` final.
    fn settle(&mut self, side: usize, upto: i64, time_s: f64) {
        let max_cells = (MAX_STRETCH_M / CELL_M) as i64;
        let s = &mut self.sides[side];
        while s.first < upto {
            let state = s.cells.pop_front().flatten().unwrap_or(Inspection::NoData);
            let k = s.first;
            s.first += 1;
            match &mut s.open {
                Some((_, st, n)) if *st == state && *n < max_cells => *n += 1,
                open => {
                    if let Some((from, st, n)) = open.take() {
                        self.closed.push((side, from, st, n, time_s));
                    }
                    *open = Some((k, state, 1));
                }
            }
        }
    }

    /// Closes everything: at the end of the run, or at a turn (the way back is a new pass).
    pub fn finish(&mut self, time_s: f64) {
        let Some(furthest_m) = self.furthest_m else {
            return;
        };
        let end = (furthest_m / CELL_M - 0.5).floor() as i64 + 1;
        for side in 0..2 {
            self.settle(side, end, time_s);
            if let Some((from, st, n)) = self.sides[side].open.take() {
                self.closed.push((side, from, st, n, time_s));
            }
        }
    }

    /// The stretches closed since the last call, by the car's side; `b_end_leading` names
    /// the rail in the direction of travel.
    pub fn take(&mut self, b_end_leading: bool) -> Vec<Stretch> {
        self.closed
            .drain(..)
            .map(|(side, from, state, n, time_s)| {
                let car_side = if side == 0 { Rail::Left } else { Rail::Right };
                let rail = if b_end_leading {
                    car_side.other()
                } else {
                    car_side
                };
                let from_m = from as f64 * CELL_M;
                Stretch {
                    id: format!(
                        "{}:coverage:{}:{from_m:.0}",
                        self.source,
                        if side == 0 { "L" } else { "R" }
                    ),
                    time_s,
                    rail,
                    from_m,
                    to_m: from_m + n as f64 * CELL_M,
                    state,
                    route_from_m: None,
                    route_to_m: None,
                    route_rail: None,
                    km_from: None,
                    km_to: None,
                    line: None,
                    track: None,
                }
            })
            .collect()
    }
}

/// How much of each rail a run inspected, and what kept the rest from it.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Summary {
    /// Per rail of the direction of travel (left, right): km by state, in [`Inspection`]'s
    /// order (no data … inspected).
    pub km: [[f64; 5]; 2],
}

impl Summary {
    /// Of a run's stretches.
    pub fn of(stretches: &[Stretch]) -> Summary {
        let mut km = [[0.0; 5]; 2];
        for s in stretches {
            km[usize::from(s.rail == Rail::Right)][s.state as usize] += s.length_m() / 1000.0;
        }
        Summary { km }
    }
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let states = [
            Inspection::NoData,
            Inspection::NoPosition,
            Inspection::Degraded,
            Inspection::TooSlow,
        ];
        write!(f, "inspected:")?;
        for (i, (rail, km)) in ["left", "right"].iter().zip(&self.km).enumerate() {
            let sep = if i == 0 { "" } else { ";" };
            write!(
                f,
                "{sep} {rail} {:.2} of {:.2} km",
                km[4],
                km.iter().sum::<f64>()
            )?;
            let not: Vec<String> = states
                .iter()
                .filter(|s| km[**s as usize] > 0.0)
                .map(|s| format!("{} {:.2} km", s.name().replace('_', " "), km[*s as usize]))
                .collect();
            if !not.is_empty() {
                write!(f, " (not: {})", not.join(", "))?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
