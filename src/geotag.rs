//! Geo-tags alarms: latitude/longitude, route chainage and σ from the run's placement on the
//! map ([`PlacementFilter`](crate::placement::PlacementFilter) over the GNSS fixes), and the alarms already published corrected
//! as that placement improves — published as a revision of the same alarm. As the run's
//! start is one constant, the latest placement is also the best one for every earlier alarm.
//! Where the map lists welds and joints, the ones the detector sees place the run to
//! decimetres; two sightings must agree before they count, since an asset register has
//! entries missing or misplaced.

use crate::alarm::Alarm;
use crate::placement::Placement;
use crate::route::{LandmarkKind, Route, RunStart};
/// A revision is published when an alarm's position moved by more than this share of its
/// new placement σ ([`Alarm::placement_sigma_m`]) …
const REVISE_MOVED_SIGMA: f64 = 0.5;
/// … (and at least this far, m) …
const REVISE_MOVED_MIN_M: f64 = 0.1;
/// … or its σ fell below this share of the published one.
const REVISE_SIGMA_RATIO: f64 = 0.7;
/// Alarms kept for correction (the oldest are final once this many came after them).
const KEEP_ALARMS: usize = 10_000;

/// Alarm classes that are sightings of a weld or a joint: TSS4 joints, TSS5 joint squats,
/// TSS6 welds, TSS10 joint squats with fastener defects. Either kind of asset is matched, as
/// the two are sometimes taken for each other.
const LANDMARK_CLASSES: [u8; 4] = [4, 5, 6, 10];
/// Sightings whose starts agree within this are the same placement. A register entry off by
/// more (misplaced, or an asset taken for another) does not join them, and a placement needs
/// two that agree: one entry alone is never trusted.
const LANDMARK_AGREE_M: f64 = 0.5;
/// A sighting is matched to the nearest weld or joint within this many σ of the fixes'
/// placement, plus 1 m.
const LANDMARK_GATE_SIGMA: f64 = 3.0;

/// Places alarms on the map (latitude/longitude, route chainage, σ) and corrects the ones
/// already published as the placement improves: from the fixes ([`PlacementFilter`](crate::placement::PlacementFilter)) and
/// from welds and joints of the map's asset register that the detector sees.
#[derive(Debug, Clone)]
pub struct AlarmPlacer {
    route: Option<Route>,
    gnss_sigma_m: f64,
    /// From the fixes alone.
    gnss: Option<Placement>,
    /// From the fixes and the landmarks: what alarms are placed with.
    placement: Option<Placement>,
    /// The start each landmark sighting gives, and its 1σ: the detector's location of the
    /// class it was seen as (the register's entries that agree are taken as exact).
    sightings: Vec<(f64, f64)>,
    /// Published alarms (their latest revision) and the run-chainage σ each came with.
    placed: std::collections::VecDeque<(Alarm, f64)>,
}

impl AlarmPlacer {
    /// Places on `route` when there is one; without, positions stay the GNSS fixes' and σ
    /// is the receiver's `gnss_sigma_m`.
    pub fn new(route: Option<Route>, gnss_sigma_m: f64) -> AlarmPlacer {
        AlarmPlacer {
            route,
            gnss_sigma_m,
            gnss: None,
            placement: None,
            sightings: Vec::new(),
            placed: Default::default(),
        }
    }

    /// The train turned round: the alarms placed so far are final (their pass is over), and
    /// the next pass is placed from its own placement and landmark sightings.
    pub fn new_pass(&mut self) {
        self.placed.clear();
        self.sightings.clear();
        self.gnss = None;
        self.placement = None;
    }

    /// Landmark sightings matched so far.
    pub fn landmark_sightings(&self) -> usize {
        self.sightings.len()
    }

    /// Sets a new alarm's position from the placement so far (its `position_sigma_m` in is
    /// the run chainage's σ) and keeps it for correction. A weld or joint seen at a listed
    /// one may improve the placement: the revisions of earlier alarms that follow are
    /// returned.
    pub fn place(&mut self, a: &mut Alarm) -> Vec<Alarm> {
        let run_sigma_m = a.position_sigma_m;
        let revised = if self.sight_landmark(a) {
            self.replace()
        } else {
            Vec::new()
        };
        self.apply(a, run_sigma_m);
        if self.route.is_some() {
            if self.placed.len() >= KEEP_ALARMS {
                self.placed.pop_front();
            }
            self.placed.push_back((a.clone(), run_sigma_m));
        }
        revised
    }

    /// A better placement from the fixes: the revisions of the alarms it moves (or makes
    /// surer) enough to matter, each with its revision number raised.
    pub fn update(&mut self, gnss: Placement) -> Vec<Alarm> {
        if self
            .gnss
            .is_some_and(|g| g.start.reverse != gnss.start.reverse)
        {
            self.sightings.clear();
        }
        self.gnss = Some(gnss);
        self.replace()
    }

    /// Whether `a` is a weld or joint at one the map lists (then its start is kept).
    fn sight_landmark(&mut self, a: &Alarm) -> bool {
        let (Some(route), Some(g)) = (&self.route, &self.gnss) else {
            return false;
        };
        if g.sigma_m == 0.0 || !LANDMARK_CLASSES.contains(&a.tss) {
            return false;
        }
        let route_m = g.start.route_m(a.chainage_m);
        let gate_m = LANDMARK_GATE_SIGMA * g.sigma_m + 1.0;
        let nearest = route
            .landmarks()
            .iter()
            .filter(|l| matches!(l.kind, LandmarkKind::Weld | LandmarkKind::Joint))
            .map(|l| l.route_chainage_m)
            .min_by(|x, y| (x - route_m).abs().total_cmp(&(y - route_m).abs()));
        match nearest {
            Some(l) if (l - route_m).abs() <= gate_m => {
                let start_m = if g.start.reverse {
                    l + a.chainage_m
                } else {
                    l - a.chainage_m
                };
                self.sightings
                    .push((start_m, crate::locate::location_sigma_m(a.tss)));
                true
            }
            _ => false,
        }
    }

    /// The placement from the fixes and the largest group of agreeing landmark sightings
    /// (two at least, consistent with the fixes), weighted by their variances.
    fn combined(&self) -> Option<Placement> {
        let g = self.gnss?;
        if g.sigma_m == 0.0 {
            return Some(g);
        }
        let best = self
            .sightings
            .iter()
            .map(|&(s, _)| {
                let group: Vec<(f64, f64)> = self
                    .sightings
                    .iter()
                    .copied()
                    .filter(|(t, _)| (t - s).abs() <= LANDMARK_AGREE_M)
                    .collect();
                let weight: f64 = group.iter().map(|(_, sd)| sd.powi(-2)).sum();
                let mean = group.iter().map(|(t, sd)| t * sd.powi(-2)).sum::<f64>() / weight;
                (group.len(), -(mean - g.start.start_m).abs(), mean, weight)
            })
            .max_by(|a, b| (a.0, a.1).partial_cmp(&(b.0, b.1)).expect("finite"));
        let Some((n, _, mean, wl)) = best else {
            return Some(g);
        };
        let consistent = (mean - g.start.start_m).abs() <= LANDMARK_GATE_SIGMA * g.sigma_m + 1.0;
        if n < 2 || !consistent {
            return Some(g);
        }
        let wg = g.sigma_m.powi(-2);
        Some(Placement {
            start: RunStart {
                start_m: (wg * g.start.start_m + wl * mean) / (wg + wl),
                reverse: g.start.reverse,
            },
            sigma_m: (wg + wl).sqrt().recip(),
        })
    }

    /// Places a stretch of the coverage on the map with the placement as it is when the
    /// stretch closes (not revised later: its ends are metres apart, the placement's σ
    /// decimetres).
    pub fn place_stretch(&self, s: &mut crate::coverage::Stretch) {
        if let (Some(route), Some(p)) = (&self.route, &self.placement) {
            let (from, to) = (p.start.route_m(s.from_m), p.start.route_m(s.to_m));
            s.route_from_m = Some(from);
            s.route_to_m = Some(to);
            s.route_rail = Some(if p.start.reverse {
                s.rail.other()
            } else {
                s.rail
            });
            let l = route.location();
            s.km_from = l.km(from);
            s.km_to = l.km(to);
            s.line.clone_from(&l.line);
            s.track.clone_from(&l.track);
        }
    }

    fn apply(&self, a: &mut Alarm, run_sigma_m: f64) {
        match (&self.route, &self.placement) {
            (Some(route), Some(p)) => {
                let route_m = p.start.route_m(a.chainage_m);
                let at = route.position(route_m);
                a.lat = at.lat;
                a.lon = at.lon;
                a.route_chainage_m = Some(route_m);
                a.route_from_m = a.from_m.map(|m| p.start.route_m(m));
                a.route_to_m = a.to_m.map(|m| p.start.route_m(m));
                a.route_rail = Some(if p.start.reverse {
                    a.rail.other()
                } else {
                    a.rail
                });
                let l = route.location();
                a.line.clone_from(&l.line);
                a.track.clone_from(&l.track);
                a.km = l.km(route_m);
                a.position_sigma_m = p.sigma_m.hypot(run_sigma_m);
            }
            // Not placed on the map (yet): the fixes' position, their error.
            _ => a.position_sigma_m = self.gnss_sigma_m.hypot(run_sigma_m),
        }
    }

    /// Places every kept alarm again with the current placement; the ones that changed
    /// enough to matter, as revisions.
    fn replace(&mut self) -> Vec<Alarm> {
        self.placement = self.combined();
        let mut out = Vec::new();
        for i in 0..self.placed.len() {
            let (old, run_sigma_m) = &self.placed[i];
            let mut a = old.clone();
            self.apply(&mut a, *run_sigma_m);
            let moved = match (old.route_chainage_m, a.route_chainage_m) {
                (Some(o), Some(n)) => (n - o).abs(),
                _ => f64::INFINITY,
            };
            // By the placement's part of σ: a defect located to metres still gets the run's
            // better placement.
            let (new_m, old_m) = (a.placement_sigma_m(), old.placement_sigma_m());
            let revise = moved > (REVISE_MOVED_SIGMA * new_m).max(REVISE_MOVED_MIN_M)
                || new_m < REVISE_SIGMA_RATIO * old_m;
            if revise {
                a.revision = old.revision + 1;
                self.placed[i].0 = a.clone();
                out.push(a);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn alarm(chainage_m: f64) -> Alarm {
        Alarm {
            lat: f64::NAN,
            lon: f64::NAN,
            ..Alarm::for_test(&format!("run:L:{chainage_m}"), chainage_m)
        }
    }

    #[test]
    fn alarms_are_placed_and_revised_only_when_it_matters() {
        let origin = crate::route::GeoPoint {
            lat: 31.2,
            lon: 121.4,
        };
        let route = Route::straight(origin, 90.0, 5000.0);
        let mut placer = AlarmPlacer::new(Some(route.clone()), 2.5);
        // Before any placement: the fixes' position and their σ.
        let mut early = alarm(20.0);
        assert!(placer.place(&mut early).is_empty());
        assert_eq!(early.route_chainage_m, None);
        assert!((early.position_sigma_m - 2.5f64.hypot(0.1)).abs() < 1e-9);
        let at = |start_m: f64, sigma_m: f64| Placement {
            start: RunStart {
                start_m,
                reverse: false,
            },
            sigma_m,
        };
        // The first placement revises it: it now lies on the map.
        let r = placer.update(at(1003.0, 2.0));
        assert_eq!(r.len(), 1);
        assert_eq!((r[0].id.as_str(), r[0].revision), (early.id.as_str(), 1));
        assert_eq!(r[0].route_chainage_m, Some(1023.0));
        let p = route.position(1023.0);
        assert!((r[0].lat - p.lat).abs() < 1e-12 && (r[0].lon - p.lon).abs() < 1e-12);
        let mut later = alarm(400.0);
        assert!(placer.place(&mut later).is_empty());
        assert_eq!(later.route_chainage_m, Some(1403.0));
        assert_eq!(later.revision, 0);
        // A small move at a similar σ changes nothing worth a revision.
        assert!(placer.update(at(1003.3, 1.9)).is_empty());
        // A σ that fell to under 0.7×, or a move of over half the σ, does.
        let r = placer.update(at(1003.3, 1.2));
        assert_eq!(r.len(), 2);
        assert_eq!(r.iter().map(|a| a.revision).collect::<Vec<_>>(), [2, 1]);
        let r = placer.update(at(1002.0, 1.2));
        assert_eq!(r.len(), 2);
        assert!((r[1].route_chainage_m.unwrap() - 1402.0).abs() < 1e-9);
        assert!((r[1].position_sigma_m - 1.2f64.hypot(0.1)).abs() < 1e-9);
    }

    #[test]
    fn after_a_turn_the_placement_of_the_way_back_leaves_the_way_out_alone() {
        let origin = crate::route::GeoPoint {
            lat: 31.2,
            lon: 121.4,
        };
        let line = crate::route::LineLocation {
            line: Some("M2".into()),
            track: Some("1".into()),
            km_at_start: Some(12.5),
        };
        let route = Route::straight(origin, 90.0, 5000.0).with_location(line);
        let mut placer = AlarmPlacer::new(Some(route), 2.5);
        let at = |start_m: f64, reverse: bool| Placement {
            start: RunStart { start_m, reverse },
            sigma_m: 1.0,
        };
        assert!(placer.update(at(1000.0, false)).is_empty());
        let mut out = alarm(300.0);
        assert!(placer.place(&mut out).is_empty());
        assert_eq!(out.route_chainage_m, Some(1300.0));
        // In the railway's terms: the map's line and track, kilometres along the map.
        let railway = |a: &Alarm| {
            (
                a.line.clone(),
                a.track.clone(),
                a.km.map(|k| (k * 1e6).round() / 1e6),
            )
        };
        assert_eq!(
            railway(&out),
            (Some("M2".into()), Some("1".into()), Some(13.8))
        );
        placer.new_pass();
        // Back from 2000 m of the map: the way out's alarm is not moved onto the way back.
        assert!(placer.update(at(4000.0, true)).is_empty());
        let mut back = alarm(2500.0);
        assert!(placer.place(&mut back).is_empty());
        assert_eq!(back.route_chainage_m, Some(1500.0));
        assert_eq!(back.route_rail, Some(back.rail.other()));
        assert_eq!(
            railway(&back),
            (Some("M2".into()), Some("1".into()), Some(14.0))
        );
    }

    #[test]
    fn without_a_map_the_sigma_is_the_receivers() {
        let mut placer = AlarmPlacer::new(None, 3.0);
        let mut a = alarm(100.0);
        assert!(placer.place(&mut a).is_empty());
        assert_eq!(a.route_chainage_m, None);
        assert_eq!((a.line, a.track, a.km), (None, None, None));
        assert!((a.position_sigma_m - 3.0f64.hypot(0.1)).abs() < 1e-9);
        assert!(placer
            .update(Placement {
                start: RunStart {
                    start_m: 0.0,
                    reverse: false
                },
                sigma_m: 0.5,
            })
            .is_empty());
    }

    #[test]
    fn welds_and_joints_at_listed_ones_place_the_run_once_two_agree() {
        use crate::route::Landmark;
        let origin = crate::route::GeoPoint {
            lat: 31.2,
            lon: 121.4,
        };
        let l = |kind, route_chainage_m| Landmark {
            kind,
            route_chainage_m,
        };
        // The run truly starts at 1000 m; the register lists the weld at 3100 m 4 m off.
        let route = Route::straight(origin, 90.0, 6000.0).with_landmarks(vec![
            l(LandmarkKind::Weld, 1500.0),
            l(LandmarkKind::Joint, 2300.0),
            l(LandmarkKind::Weld, 3104.0),
        ]);
        let mut placer = AlarmPlacer::new(Some(route), 2.5);
        let fixes = Placement {
            start: RunStart {
                start_m: 1001.5,
                reverse: false,
            },
            sigma_m: 1.0,
        };
        assert!(placer.update(fixes).is_empty());
        let classed = |at: f64, tss: u8| Alarm { tss, ..alarm(at) };
        // A squat beside the weld is no sighting of it.
        let mut squat = classed(499.0, 2);
        assert!(placer.place(&mut squat).is_empty());
        assert_eq!(placer.landmark_sightings(), 0);
        // One weld seen: not trusted alone.
        let mut weld = classed(500.0, 6);
        assert!(placer.place(&mut weld).is_empty());
        assert_eq!(weld.route_chainage_m, Some(1501.5));
        // A joint agreeing with it: the run is placed to decimetres, earlier alarms revised.
        let mut joint = classed(1300.0, 4);
        let revised = placer.place(&mut joint);
        assert_eq!(revised.len(), 2, "{revised:?}");
        // The fixes' σ 1 m and the two sightings' (a weld's and a joint's location σ),
        // weighted by their variances.
        let sd = crate::locate::LOCATION_SIGMA_M;
        let wl = sd[5].powi(-2) + sd[3].powi(-2);
        let expect = (1001.5 + wl * 1000.0) / (1.0 + wl);
        assert!((joint.route_chainage_m.unwrap() - (expect + 1300.0)).abs() < 1e-9);
        let sigma_m = (1.0 + wl).sqrt().recip();
        assert!((joint.position_sigma_m - sigma_m.hypot(0.1)).abs() < 1e-9);
        assert!(revised
            .iter()
            .all(|a| (a.route_chainage_m.unwrap() - a.chainage_m - expect).abs() < 1e-9));
        // The misplaced weld agrees with neither: nothing moves.
        let mut off = classed(2100.0, 6);
        assert!(placer.place(&mut off).is_empty());
        assert_eq!(placer.landmark_sightings(), 3);
        assert!((off.route_chainage_m.unwrap() - (expect + 2100.0)).abs() < 1e-9);
    }
}
