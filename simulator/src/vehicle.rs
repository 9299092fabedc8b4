//! The vehicle: a metro car as 7 rigid bodies (car body, two bogies, four wheelsets).
//!
//! Degrees of freedom (vertical, all positive downward, measured from static equilibrium on
//! a rigid track): car body bounce/pitch/roll, each bogie bounce/pitch/roll, each wheelset
//! bounce/roll — 17 in all. Pitch is positive nose-down, roll positive left-side-down. The
//! study's model lists bounce and pitch; the rolls are added so that the left and right axle
//! boxes see different signals when only one rail is defective.

use crate::scenario::{Payload, Preset};

/// Standard gravity.
pub const GRAVITY_MPS2: f64 = 9.80665;

/// Number of axles of the car.
pub const AXLES: usize = 4;

/// Vehicle parameters. Sources are listed in `simulator/README.md`.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleParams {
    /// Car body mass including passengers.
    pub car_body_mass_kg: f64,
    /// Car body pitch inertia.
    pub car_body_pitch_inertia_kgm2: f64,
    /// Car body roll inertia.
    pub car_body_roll_inertia_kgm2: f64,
    /// Bogie frame mass (without wheelsets).
    pub bogie_mass_kg: f64,
    /// Bogie pitch inertia.
    pub bogie_pitch_inertia_kgm2: f64,
    /// Bogie roll inertia.
    pub bogie_roll_inertia_kgm2: f64,
    /// Wheelset mass (unsprung, with axle boxes).
    pub wheelset_mass_kg: f64,
    /// Wheelset roll inertia.
    pub wheelset_roll_inertia_kgm2: f64,
    /// Primary suspension stiffness per axle box.
    pub primary_stiffness_n_per_m: f64,
    /// Primary suspension damping per axle box.
    pub primary_damping_ns_per_m: f64,
    /// Secondary (air spring) stiffness per spring, two per bogie.
    pub secondary_stiffness_n_per_m: f64,
    /// Secondary vertical damping per spring.
    pub secondary_damping_ns_per_m: f64,
    /// Half the distance between bogie centres.
    pub half_bogie_distance_m: f64,
    /// Half the bogie wheelbase.
    pub half_wheelbase_m: f64,
    /// Half the lateral distance between the axle boxes (primary springs, accelerometers).
    pub half_axlebox_span_m: f64,
    /// Half the lateral distance between the air springs.
    pub half_secondary_span_m: f64,
    /// Half the lateral distance between the wheel–rail contact points.
    pub half_contact_span_m: f64,
    /// Nominal rolling radius.
    pub wheel_radius_m: f64,
    /// Hertz contact constant G in δ = G·P^(2/3).
    pub hertz_g_m_per_n23: f64,
}

impl VehicleParams {
    /// Parameters of a preset at a load case.
    pub fn preset(preset: Preset, payload: Payload) -> VehicleParams {
        match preset {
            Preset::MetroB => Self::metro_b(payload),
        }
    }

    /// A metro B car (19 m body, 12.6 m bogie centres, 2.2 m wheelbase).
    pub fn metro_b(payload: Payload) -> VehicleParams {
        // Tare car body 24 t; 60 kg per passenger; B car: 36 seats, 240 passengers at AW2,
        // 310 at AW3 (6 and 9 standing per m²).
        let passengers = match payload {
            Payload::Aw0 => 0.0,
            Payload::Aw1 => 36.0,
            Payload::Aw2 => 240.0,
            Payload::Aw3 => 310.0,
        };
        let car_body_mass_kg = 24_000.0 + 60.0 * passengers;
        let wheel_radius_m = 0.42;
        VehicleParams {
            car_body_mass_kg,
            // Uniform box 19 m long, 2.8 m wide, 2.5 m effective height.
            car_body_pitch_inertia_kgm2: car_body_mass_kg * 19.0_f64.powi(2) / 12.0,
            car_body_roll_inertia_kgm2: car_body_mass_kg * (2.8_f64.powi(2) + 2.5_f64.powi(2))
                / 12.0,
            bogie_mass_kg: 3000.0,
            bogie_pitch_inertia_kgm2: 2000.0,
            bogie_roll_inertia_kgm2: 1800.0,
            wheelset_mass_kg: 1700.0,
            wheelset_roll_inertia_kgm2: 800.0,
            primary_stiffness_n_per_m: 0.8e6,
            primary_damping_ns_per_m: 10.0e3,
            secondary_stiffness_n_per_m: 0.25e6,
            secondary_damping_ns_per_m: 20.0e3,
            half_bogie_distance_m: 6.3,
            half_wheelbase_m: 1.1,
            half_axlebox_span_m: 1.0,
            half_secondary_span_m: 1.0,
            half_contact_span_m: 0.7465,
            wheel_radius_m,
            // Zhai: G = 4.57·R^-0.149·1e-8 m/N^(2/3) for a conical tread.
            hertz_g_m_per_n23: 4.57e-8 * wheel_radius_m.powf(-0.149),
        }
    }

    /// Static load of one wheel on a level track.
    pub fn static_wheel_load_n(&self) -> f64 {
        (self.car_body_mass_kg / 8.0 + self.bogie_mass_kg / 4.0 + self.wheelset_mass_kg / 2.0)
            * GRAVITY_MPS2
    }

    /// Hertz compression under a load.
    pub fn hertz_compression_m(&self, load_n: f64) -> f64 {
        self.hertz_g_m_per_n23 * load_n.max(0.0).powf(2.0 / 3.0)
    }

    /// Hertz force for a compression; zero when the wheel lifts off.
    #[inline]
    pub fn hertz_force_n(&self, compression_m: f64) -> f64 {
        if compression_m <= 0.0 {
            0.0
        } else {
            let r = compression_m / self.hertz_g_m_per_n23;
            r * r.sqrt()
        }
    }

    /// Longitudinal offset of each axle from the car centre, leading axle first.
    pub fn axle_offsets_m(&self) -> [f64; AXLES] {
        let (c, t) = (self.half_bogie_distance_m, self.half_wheelbase_m);
        [c + t, c - t, -c + t, -c - t]
    }
}

/// Index helpers into the 17-element state vector.
const CB: usize = 0; // car body z, pitch, roll
const BG: usize = 3; // bogie k: 3 + 3k .. z, pitch, roll
const WS: usize = 9; // wheelset j: 9 + 2j .. z, roll
/// Number of degrees of freedom.
pub const DOF: usize = 17;

/// Side sign: left = +1 (roll positive left-side-down), right = −1.
pub const SIDE_SIGN: [f64; 2] = [1.0, -1.0];

/// The vehicle's motion.
#[derive(Debug, Clone)]
pub struct VehicleState {
    /// Displacements (m, rad).
    pub q: [f64; DOF],
    /// Velocities.
    pub qd: [f64; DOF],
    /// Accelerations of the last step.
    pub qdd: [f64; DOF],
    inv_mass: [f64; DOF],
}

impl VehicleState {
    /// At rest in static equilibrium.
    pub fn at_rest(p: &VehicleParams) -> VehicleState {
        let mut m = [0.0; DOF];
        m[CB] = p.car_body_mass_kg;
        m[CB + 1] = p.car_body_pitch_inertia_kgm2;
        m[CB + 2] = p.car_body_roll_inertia_kgm2;
        for k in 0..2 {
            m[BG + 3 * k] = p.bogie_mass_kg;
            m[BG + 3 * k + 1] = p.bogie_pitch_inertia_kgm2;
            m[BG + 3 * k + 2] = p.bogie_roll_inertia_kgm2;
        }
        for j in 0..AXLES {
            m[WS + 2 * j] = p.wheelset_mass_kg;
            m[WS + 2 * j + 1] = p.wheelset_roll_inertia_kgm2;
        }
        VehicleState {
            q: [0.0; DOF],
            qd: [0.0; DOF],
            qdd: [0.0; DOF],
            inv_mass: m.map(|v| 1.0 / v),
        }
    }

    /// Places the wheelsets on given contact displacements (down positive, per axle and side)
    /// and moves the sprung masses with them, leaving the suspension at its static deflection.
    pub fn place_on(&mut self, p: &VehicleParams, contact_m: [[f64; 2]; AXLES]) {
        let b0 = p.half_contact_span_m;
        for (j, c) in contact_m.iter().enumerate() {
            self.q[WS + 2 * j] = 0.5 * (c[0] + c[1]);
            self.q[WS + 2 * j + 1] = (c[0] - c[1]) / (2.0 * b0);
        }
        let lt = p.half_wheelbase_m;
        for k in 0..2 {
            let (a, b) = (WS + 4 * k, WS + 4 * k + 2);
            self.q[BG + 3 * k] = 0.5 * (self.q[a] + self.q[b]);
            self.q[BG + 3 * k + 1] = (self.q[a] - self.q[b]) / (2.0 * lt);
            self.q[BG + 3 * k + 2] = 0.5 * (self.q[a + 1] + self.q[b + 1]);
        }
        let lc = p.half_bogie_distance_m;
        self.q[CB] = 0.5 * (self.q[BG] + self.q[BG + 3]);
        self.q[CB + 1] = (self.q[BG] - self.q[BG + 3]) / (2.0 * lc);
        self.q[CB + 2] = 0.5 * (self.q[BG + 2] + self.q[BG + 5]);
        self.qd = [0.0; DOF];
        self.qdd = [0.0; DOF];
    }

    /// Vertical displacement of the wheel of `axle` on `side` at the contact point.
    #[inline]
    pub fn wheel_contact_m(&self, p: &VehicleParams, axle: usize, side: usize) -> f64 {
        self.q[WS + 2 * axle] + SIDE_SIGN[side] * p.half_contact_span_m * self.q[WS + 2 * axle + 1]
    }

    /// Vertical acceleration of an axle box, positive UP (as an accelerometer mounted on top
    /// of the box reads it, gravity removed).
    #[inline]
    pub fn axlebox_accel_up_mps2(&self, p: &VehicleParams, axle: usize, side: usize) -> f64 {
        -(self.qdd[WS + 2 * axle]
            + SIDE_SIGN[side] * p.half_axlebox_span_m * self.qdd[WS + 2 * axle + 1])
    }

    /// Computes accelerations for the given wheel–rail forces (N, absolute, per axle/side),
    /// then advances velocities and displacements by `dt_s` (symplectic Euler).
    pub fn step(
        &mut self,
        p: &VehicleParams,
        contact_force_n: &[[f64; 2]; AXLES],
        p0: f64,
        dt_s: f64,
    ) {
        let mut f = [0.0; DOF];
        let (q, qd) = (&self.q, &self.qd);
        // Secondary suspension: bogie k at longitudinal ±lc, springs at lateral ±b2.
        for k in 0..2 {
            let lc = if k == 0 {
                p.half_bogie_distance_m
            } else {
                -p.half_bogie_distance_m
            };
            let b = BG + 3 * k;
            for s in SIDE_SIGN {
                let arm = s * p.half_secondary_span_m;
                let d = (q[b] + arm * q[b + 2]) - (q[CB] + lc * q[CB + 1] + arm * q[CB + 2]);
                let v = (qd[b] + arm * qd[b + 2]) - (qd[CB] + lc * qd[CB + 1] + arm * qd[CB + 2]);
                let force = p.secondary_stiffness_n_per_m * d + p.secondary_damping_ns_per_m * v;
                f[CB] += force;
                f[CB + 1] += lc * force;
                f[CB + 2] += arm * force;
                f[b] -= force;
                f[b + 2] -= arm * force;
            }
        }
        // Primary suspension and contact.
        for j in 0..AXLES {
            let k = j / 2;
            let b = BG + 3 * k;
            let lt = if j % 2 == 0 {
                p.half_wheelbase_m
            } else {
                -p.half_wheelbase_m
            };
            let w = WS + 2 * j;
            for (side, s) in SIDE_SIGN.iter().enumerate() {
                let arm = s * p.half_axlebox_span_m;
                let d = (q[w] + arm * q[w + 1]) - (q[b] + lt * q[b + 1] + arm * q[b + 2]);
                let v = (qd[w] + arm * qd[w + 1]) - (qd[b] + lt * qd[b + 1] + arm * qd[b + 2]);
                let force = p.primary_stiffness_n_per_m * d + p.primary_damping_ns_per_m * v;
                f[b] += force;
                f[b + 1] += lt * force;
                f[b + 2] += arm * force;
                f[w] -= force;
                f[w + 1] -= arm * force;
                let dc = p0 - contact_force_n[j][side];
                f[w] += dc;
                f[w + 1] += s * p.half_contact_span_m * dc;
            }
        }
        for i in 0..DOF {
            self.qdd[i] = f[i] * self.inv_mass[i];
            self.qd[i] += dt_s * self.qdd[i];
            self.q[i] += dt_s * self.qd[i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metro_b_masses_are_in_the_stated_ranges() {
        let p = VehicleParams::metro_b(Payload::Aw2);
        assert!((35_000.0..=40_000.0).contains(&p.car_body_mass_kg));
        assert!((1400.0..=2000.0).contains(&p.wheelset_mass_kg));
        assert_eq!(p.wheel_radius_m, 0.42);
        let light = VehicleParams::metro_b(Payload::Aw0);
        let heavy = VehicleParams::metro_b(Payload::Aw3);
        assert!(light.car_body_mass_kg < p.car_body_mass_kg);
        assert!(heavy.car_body_mass_kg > p.car_body_mass_kg);
    }

    #[test]
    fn static_wheel_load_matches_hand_calculation() {
        let p = VehicleParams::metro_b(Payload::Aw2);
        // (38.4 t / 8 + 3 t / 4 + 1.7 t / 2) · g
        let hand = (4800.0 + 750.0 + 850.0) * 9.80665;
        assert!((p.static_wheel_load_n() - hand).abs() < 1e-6);
    }

    #[test]
    fn hertz_force_inverts_compression_and_has_no_tension() {
        let p = VehicleParams::metro_b(Payload::Aw2);
        let d = p.hertz_compression_m(62_000.0);
        assert!((p.hertz_force_n(d) - 62_000.0).abs() < 1e-6);
        assert_eq!(p.hertz_force_n(-1e-5), 0.0);
        // Force grows as δ^1.5.
        let ratio = p.hertz_force_n(2.0 * d) / p.hertz_force_n(d);
        assert!((ratio - 2f64.powf(1.5)).abs() < 1e-9);
    }

    #[test]
    fn car_at_rest_with_static_contact_stays_at_rest() {
        let p = VehicleParams::metro_b(Payload::Aw2);
        let p0 = p.static_wheel_load_n();
        let mut s = VehicleState::at_rest(&p);
        for _ in 0..1000 {
            s.step(&p, &[[p0; 2]; AXLES], p0, 1e-4);
        }
        assert!(s.q.iter().all(|v| v.abs() < 1e-15));
    }

    #[test]
    fn extra_load_on_one_wheel_rolls_the_wheelset_toward_the_other_side() {
        let p = VehicleParams::metro_b(Payload::Aw2);
        let p0 = p.static_wheel_load_n();
        let mut s = VehicleState::at_rest(&p);
        let mut f = [[p0; 2]; AXLES];
        f[0][0] += 1000.0; // rail pushes the left wheel of axle 1 up harder
        s.step(&p, &f, p0, 1e-4);
        assert!(s.axlebox_accel_up_mps2(&p, 0, 0) > 0.0);
        assert!(s.axlebox_accel_up_mps2(&p, 0, 0) > s.axlebox_accel_up_mps2(&p, 0, 1));
        assert_eq!(s.axlebox_accel_up_mps2(&p, 2, 0), 0.0);
    }
}
