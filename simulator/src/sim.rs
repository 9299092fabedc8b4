//! The coupled vehicle–track simulation: one car on two rails, stepped in time.

use crate::profile::{
    class_spectra, Irregularity, RailProfile, RandomIrregularity, PROFILE_STEP_M,
};
use crate::rail::{Fastener, FastenerField, RailParams, RailSegment};
use crate::scenario::{DefectSpec, Direction, Scenario, WheelDefectSpec};
use crate::sensor::SensorChain;
use crate::vehicle::{VehicleParams, VehicleState, AXLES};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::collections::VecDeque;

/// Number of accelerometer channels (4 axles × 2 sides).
pub const CHANNELS: usize = 8;

/// Channel names, in output order.
pub const CHANNEL_NAMES: [&str; CHANNELS] = [
    "axle1-left",
    "axle1-right",
    "axle2-left",
    "axle2-right",
    "axle3-left",
    "axle3-right",
    "axle4-left",
    "axle4-right",
];

/// The internal rate is the output rate times the smallest integer that reaches this.
pub const MIN_INTERNAL_RATE_HZ: f64 = 60_000.0;

/// Numerical settings that are not part of a scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct SimOptions {
    /// Rail modelled beyond the outer wheels of each bogie, each side.
    pub rail_margin_m: f64,
    /// Distance run before chainage 0 so start-up transients have died out.
    pub run_in_m: f64,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            rail_margin_m: 5.0,
            run_in_m: 20.0,
        }
    }
}

/// Fastener properties of one rail: healthy except where fastener defects are.
#[derive(Debug, Clone)]
pub struct FastenerTable {
    base: Fastener,
    /// (first index, last index, stiffness factor, damping factor)
    defects: Vec<(i64, i64, f64, f64)>,
}

impl FastenerTable {
    /// The table for rail `rail` (0 = left) from a scenario's defects.
    pub fn from_defects(defects: &[DefectSpec], rail: usize, spacing_m: f64) -> FastenerTable {
        let defects = defects
            .iter()
            .filter(|d| d.rail().covers(rail))
            .filter_map(|d| match *d {
                DefectSpec::Fastener {
                    at_m,
                    count,
                    stiffness_factor,
                    damping_factor,
                    ..
                } => {
                    let (first, last) = fastener_indices(at_m, count, spacing_m);
                    Some((first, last, stiffness_factor, damping_factor))
                }
                _ => None,
            })
            .collect();
        FastenerTable {
            base: Fastener::HEALTHY,
            defects,
        }
    }
}

/// Global indices of the `count` fasteners nearest a chainage.
pub fn fastener_indices(at_m: f64, count: u32, spacing_m: f64) -> (i64, i64) {
    let first = (at_m / spacing_m - (count as f64 - 1.0) / 2.0).round() as i64;
    (first, first + count as i64 - 1)
}

impl FastenerField for FastenerTable {
    fn fastener(&self, index: i64) -> Fastener {
        let mut f = self.base;
        for &(a, b, kf, cf) in &self.defects {
            if (a..=b).contains(&index) {
                f.stiffness_n_per_m *= kf;
                f.damping_ns_per_m *= cf;
            }
        }
        f
    }
}

/// Radius reduction of one wheel as a function of distance rolled.
#[derive(Debug, Clone, Default)]
struct WheelShape {
    circumference_m: f64,
    flat_length_m: f64,
    flat_depth_m: f64,
    oor_amplitude_m: f64,
    oor_order: f64,
}

impl WheelShape {
    fn from_specs(specs: &[WheelDefectSpec], axle: usize, side: usize, radius_m: f64) -> Self {
        let mut w = WheelShape {
            circumference_m: 2.0 * std::f64::consts::PI * radius_m,
            ..Default::default()
        };
        for s in specs
            .iter()
            .filter(|s| s.axle as usize == axle + 1 && s.rail.covers(side))
        {
            if s.flat_length_mm > 0.0 {
                w.flat_length_m = s.flat_length_mm * 1e-3;
                // Depth of a fresh flat of this chord length: l²/(16R).
                w.flat_depth_m = w.flat_length_m.powi(2) / (16.0 * radius_m);
            }
            w.oor_amplitude_m = s.oor_amplitude_mm * 1e-3;
            w.oor_order = s.oor_order as f64;
        }
        w
    }

    #[inline]
    fn reduction_m(&self, rolled_m: f64) -> f64 {
        let mut r = 0.0;
        if self.flat_length_m > 0.0 {
            let s = rolled_m.rem_euclid(self.circumference_m) - 0.5 * self.circumference_m;
            if s.abs() < 0.5 * self.flat_length_m {
                // Rounded (haversine) flat.
                r += 0.5
                    * self.flat_depth_m
                    * (1.0 + (2.0 * std::f64::consts::PI * s / self.flat_length_m).cos());
            }
        }
        if self.oor_amplitude_m > 0.0 {
            let th = rolled_m / self.circumference_m * 2.0 * std::f64::consts::PI;
            r += self.oor_amplitude_m * (self.oor_order * th).cos();
        }
        r
    }
}

/// One output sample of all channels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time since the leading axle passed chainage 0.
    pub time_s: f64,
    /// True chainage of axle 1.
    pub chainage_m: f64,
    /// True speed.
    pub speed_mps: f32,
    /// Axle-box vertical acceleration, positive up, per channel.
    pub accel_mps2: [f32; CHANNELS],
}

/// A running simulation of one scenario.
pub struct Simulation {
    veh: VehicleParams,
    state: VehicleState,
    p0: f64,
    delta0: f64,
    /// `segments[rail][bogie]`.
    segments: [[RailSegment; 2]; 2],
    fasteners: [FastenerTable; 2],
    profiles: [RailProfile; 2],
    wheels: [[WheelShape; 2]; AXLES],
    sensor: SensorChain,
    /// Axle positions relative to axle 1 (0, −2lt, −2lc, −2lc−2lt).
    axle_lag_m: [f64; AXLES],
    margin_m: f64,
    dt_s: f64,
    t_s: f64,
    x1_m: f64,
    speed_mps: f64,
    contact_n: [[f64; 2]; AXLES],
    scenario: Scenario,
    jitter: f64,
    jitter_rng: ChaCha8Rng,
    /// (t, x, v) of recent internal steps, to undo the decimation filter's delay.
    history: VecDeque<(f64, f64, f64)>,
    delay: usize,
    t_first_s: Option<f64>,
    out_buf: [f32; CHANNELS],
    length_m: f64,
    follow: bool,
}

impl Simulation {
    /// Builds the simulation of a validated scenario.
    pub fn new(scenario: &Scenario, opts: &SimOptions) -> Simulation {
        let veh = VehicleParams::preset(scenario.vehicle.preset, scenario.vehicle.payload);
        let rail = RailParams::rail_60kg();
        let decimation = (MIN_INTERNAL_RATE_HZ / scenario.sample_rate_hz).ceil() as usize;
        let dt_s = 1.0 / (scenario.sample_rate_hz * decimation as f64);
        let p0 = veh.static_wheel_load_n();
        let delta0 = veh.hertz_compression_m(p0);
        let offs = veh.axle_offsets_m();
        let axle_lag_m = offs.map(|o| o - offs[0]);
        let spacing = scenario.track.fastener_spacing_m;
        let x1 = -opts.run_in_m;
        let rear_start = x1 + axle_lag_m[AXLES - 1];
        let history_m = -axle_lag_m[AXLES - 1] + 2.0;
        let spectra = class_spectra(scenario.track.irregularity);
        let ramp = (rear_start - 1.0, rear_start + 9.0);
        let profiles = [0usize, 1].map(|r| {
            let defects = scenario
                .defect
                .iter()
                .filter(|d| d.rail().covers(r))
                .cloned()
                .collect();
            // Each rail's irregularity is its track rail's: a run the other way has the
            // track's right rail on its left and meets the profile from the far end.
            let origin_m = rear_start - 2.0;
            let backward = scenario.direction == Direction::Decreasing;
            let track_rail = if backward { 1 - r } else { r };
            let random = spectra.map(|(g, rough)| {
                let gen = RandomIrregularity::new(
                    g,
                    rough,
                    scenario
                        .track_seed()
                        .wrapping_mul(31)
                        .wrapping_add(track_rail as u64 + 1),
                );
                if backward {
                    // Run chainage x is track chainage L − x; the track's own run generated
                    // its grid from `origin_m` on.
                    let n = ((scenario.track.length_m - 2.0 * origin_m) / PROFILE_STEP_M).round()
                        as usize;
                    Irregularity::backward(gen, n)
                } else {
                    Irregularity::Forward(Box::new(gen))
                }
            });
            RailProfile::new(
                defects,
                random,
                veh.wheel_radius_m,
                origin_m,
                history_m,
                ramp,
            )
        });
        let fasteners =
            [0usize, 1].map(|r| FastenerTable::from_defects(&scenario.defect, r, spacing));
        let window = 2.0 * veh.half_wheelbase_m + 2.0 * opts.rail_margin_m + spacing;
        let mut segments = [0usize, 1].map(|r| {
            [0usize, 1].map(|b| {
                let rear = x1 + axle_lag_m[2 * b + 1];
                RailSegment::new(
                    &rail,
                    &fasteners[r],
                    spacing,
                    rear - opts.rail_margin_m,
                    window,
                    dt_s,
                )
            })
        });
        for (r, segs) in segments.iter_mut().enumerate() {
            for (b, seg) in segs.iter_mut().enumerate() {
                let loads = [
                    (x1 + axle_lag_m[2 * b], p0),
                    (x1 + axle_lag_m[2 * b + 1], p0),
                ];
                let _ = r;
                seg.relax_static(&loads, 8000);
            }
        }
        // `[[wheel]]` names the car's wheel; the simulation counts from the front.
        let lead = scenario.vehicle.leading_end;
        let wheels: [[WheelShape; 2]; AXLES] = std::array::from_fn(|j| {
            std::array::from_fn(|s| {
                let car = lead.car_channel(2 * j + s);
                WheelShape::from_specs(&scenario.wheel, car / 2, car % 2, veh.wheel_radius_m)
            })
        });
        let mut profiles = profiles;
        let mut contact = [[0.0; 2]; AXLES];
        for j in 0..AXLES {
            let x = x1 + axle_lag_m[j];
            for s in 0..2 {
                let wr = segments[s][j / 2].deflection_at(x);
                let p = profiles[s].wheel_height_m(x);
                contact[j][s] = wr - p + wheels[j][s].reduction_m(x);
            }
        }
        let mut state = VehicleState::at_rest(&veh);
        state.place_on(&veh, contact);
        let sensor = SensorChain::new(
            CHANNELS,
            scenario.sample_rate_hz,
            decimation,
            scenario.sensor.bandwidth_hz,
            scenario.sensor.highpass_hz,
            scenario.sensor.noise_rms_mps2,
            scenario.seed,
        );
        let delay = sensor.group_delay_samples();
        let mut sim = Simulation {
            veh,
            state,
            p0,
            delta0,
            segments,
            fasteners,
            profiles,
            wheels,
            sensor,
            axle_lag_m,
            margin_m: opts.rail_margin_m,
            dt_s,
            t_s: 0.0,
            x1_m: x1,
            speed_mps: scenario.speed_at(0.0),
            contact_n: [[p0; 2]; AXLES],
            jitter: 0.0,
            jitter_rng: ChaCha8Rng::seed_from_u64(scenario.seed ^ 0x0051_eed5),
            scenario: scenario.clone(),
            history: VecDeque::with_capacity(delay + 2),
            delay,
            t_first_s: None,
            out_buf: [0.0; CHANNELS],
            length_m: scenario.track.length_m,
            follow: true,
        };
        sim.speed_mps = sim.speed_now();
        sim
    }

    fn speed_now(&self) -> f64 {
        let base = self.scenario.speed_at(self.x1_m.max(0.0));
        base * (1.0 + self.scenario.speed_jitter * self.jitter).max(0.05)
    }

    /// Whether the rail windows move with the car (default). Only for the continuity check,
    /// which compares against windows long enough never to move.
    pub fn set_windows_follow(&mut self, follow: bool) {
        self.follow = follow;
    }

    /// Internal time step.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// Chainage of axle 1 now.
    pub fn chainage_m(&self) -> f64 {
        self.x1_m
    }

    /// Wheel–rail force of the last step.
    pub fn contact_force_n(&self, axle: usize, side: usize) -> f64 {
        self.contact_n[axle][side]
    }

    /// Static wheel load.
    pub fn static_wheel_load_n(&self) -> f64 {
        self.p0
    }

    /// The vehicle parameters in use.
    pub fn vehicle(&self) -> &VehicleParams {
        &self.veh
    }

    /// Total rail-window shifts so far (all windows).
    pub fn window_shifts(&self) -> u64 {
        self.segments.iter().flatten().map(|s| s.shifts()).sum()
    }

    /// Whether axle 1 (as delayed to the output) has passed the end of the track.
    pub fn finished(&self) -> bool {
        self.history
            .front()
            .is_some_and(|&(_, x, _)| x >= self.length_m)
    }

    /// Advances one internal step; returns an output sample when one is due and axle 1 is
    /// within the track.
    pub fn step(&mut self) -> Option<Sample> {
        let veh = &self.veh;
        for j in 0..AXLES {
            let x = self.x1_m + self.axle_lag_m[j];
            for s in 0..2 {
                let wr = self.segments[s][j / 2].deflection_at(x);
                let p = self.profiles[s].wheel_height_m(x);
                let delta = self.delta0 + self.state.wheel_contact_m(veh, j, s) - wr + p
                    - self.wheels[j][s].reduction_m(x);
                self.contact_n[j][s] = veh.hertz_force_n(delta);
            }
        }
        self.state.step(veh, &self.contact_n, self.p0, self.dt_s);
        for s in 0..2 {
            for b in 0..2 {
                let seg = &mut self.segments[s][b];
                for j in [2 * b, 2 * b + 1] {
                    seg.add_force(self.x1_m + self.axle_lag_m[j], self.contact_n[j][s]);
                }
                seg.step();
                if self.follow {
                    seg.follow(
                        self.x1_m + self.axle_lag_m[2 * b + 1],
                        self.margin_m,
                        &self.fasteners[s],
                    );
                }
            }
        }
        let mut acc = [0.0; CHANNELS];
        for (c, a) in acc.iter_mut().enumerate() {
            *a = self.state.axlebox_accel_up_mps2(veh, c / 2, c % 2);
        }
        self.history
            .push_back((self.t_s, self.x1_m, self.speed_mps));
        if self.history.len() > self.delay + 1 {
            self.history.pop_front();
        }
        self.t_s += self.dt_s;
        self.x1_m += self.speed_mps * self.dt_s;
        let due = self.sensor.push(&acc, &mut self.out_buf);
        if due {
            // Slow random speed variation (OU process over distance, 200 m correlation).
            let n: f64 = StandardNormal.sample(&mut self.jitter_rng);
            let dx = self.speed_mps * self.dt_s * self.sensor_decimation() as f64;
            let a = dx / 200.0;
            self.jitter += -a * self.jitter + (2.0 * a).sqrt() * n;
            self.speed_mps = self.speed_now();
        }
        if !due || self.history.len() <= self.delay {
            return None;
        }
        let (t, x, v) = *self.history.front().expect("history holds delay+1 steps");
        if x < 0.0 || x >= self.length_m {
            return None;
        }
        let t0 = *self.t_first_s.get_or_insert(t);
        Some(Sample {
            time_s: t - t0,
            chainage_m: x,
            speed_mps: v as f32,
            accel_mps2: self.out_buf,
        })
    }

    fn sensor_decimation(&self) -> usize {
        (1.0 / (self.dt_s * self.scenario.sample_rate_hz)).round() as usize
    }

    /// Runs to the next output sample; `None` at the end of the track.
    pub fn next_sample(&mut self) -> Option<Sample> {
        loop {
            if self.finished() {
                return None;
            }
            if let Some(s) = self.step() {
                return Some(s);
            }
        }
    }
}
