//! The rail: a Timoshenko beam on discrete fasteners, solved by explicit finite differences
//! on a window of track that moves with the load.
//!
//! Why Timoshenko: the output must be right to 2.5 kHz. Euler–Bernoulli puts the 60 kg/m
//! rail's pinned-pinned resonance (0.6 m bays) at ~1440 Hz; shear deformation and rotary
//! inertia bring it to ~1070 Hz, where it is measured (~1050 Hz). Above ~500 Hz the
//! difference is no longer small, so Euler–Bernoulli would misplace every impact response.
//!
//! Discretisation: deflection `w` at nodes spaced `h`, cross-section rotation `ψ` at the
//! midpoints (a staggered grid), leapfrog (symplectic Euler) in time. Fasteners sit on nodes;
//! both rail ends are free, and a 2 m absorbing layer (viscous damping to ground rising
//! quadratically toward each end) swallows the waves that reach them.
//!
//! Moving window: memory and cost per step do not depend on run length. When the load has
//! moved one fastener bay further into the window, the rearmost bay is dropped and a bay of
//! rail at rest is added at the front; because node spacing divides the bay and the window
//! start stays on a fastener, the grid and all indices simply shift — there is no
//! interpolation and no restart, so the solution carries on smoothly.

/// Cross-section and material of the rail.
#[derive(Debug, Clone, PartialEq)]
pub struct RailParams {
    /// Young's modulus.
    pub youngs_modulus_pa: f64,
    /// Second moment of area (vertical bending).
    pub second_moment_m4: f64,
    /// Mass per metre.
    pub mass_per_m_kg: f64,
    /// Cross-section area.
    pub area_m2: f64,
    /// Shear modulus.
    pub shear_modulus_pa: f64,
    /// Timoshenko shear coefficient (vertical).
    pub shear_coefficient: f64,
}

impl RailParams {
    /// The 60 kg/m rail (CHN60/UIC60 class), Zhai et al. 2004 values.
    pub fn rail_60kg() -> RailParams {
        RailParams {
            youngs_modulus_pa: 2.059e11,
            second_moment_m4: 3.217e-5,
            mass_per_m_kg: 60.64,
            area_m2: 7.745e-3,
            // G = E / (2(1 + ν)), ν = 0.3.
            shear_modulus_pa: 2.059e11 / 2.6,
            // Vertical shear coefficient of a rail section (Thompson, Railway Noise and Vibration, 2009).
            shear_coefficient: 0.4,
        }
    }

    /// Bending stiffness EI.
    pub fn ei(&self) -> f64 {
        self.youngs_modulus_pa * self.second_moment_m4
    }

    /// Shear stiffness κGA.
    pub fn kga(&self) -> f64 {
        self.shear_coefficient * self.shear_modulus_pa * self.area_m2
    }

    /// Rotary inertia per metre, ρI.
    pub fn rho_i(&self) -> f64 {
        self.mass_per_m_kg / self.area_m2 * self.second_moment_m4
    }

    /// First bending frequency of a simply supported Timoshenko span (exact, analytic): the
    /// pinned-pinned resonance of a rail on supports at this spacing.
    pub fn pinned_pinned_hz(&self, span_m: f64) -> f64 {
        let k = std::f64::consts::PI / span_m;
        let (m, ri, kga, ei) = (self.mass_per_m_kg, self.rho_i(), self.kga(), self.ei());
        let a11 = kga * k * k / m;
        let a12 = -kga * k / m;
        let a21 = -kga * k / ri;
        let a22 = (ei * k * k + kga) / ri;
        let tr = a11 + a22;
        let det = a11 * a22 - a12 * a21;
        let w2 = 0.5 * (tr - (tr * tr - 4.0 * det).sqrt());
        w2.sqrt() / (2.0 * std::f64::consts::PI)
    }
}

/// Properties of one fastener (rail pad and clip), per rail.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fastener {
    /// Vertical stiffness.
    pub stiffness_n_per_m: f64,
    /// Vertical damping.
    pub damping_ns_per_m: f64,
}

impl Fastener {
    /// A healthy fastener: 65 MN/m, 75 kN·s/m (Zhai et al. 2004).
    pub const HEALTHY: Fastener = Fastener {
        stiffness_n_per_m: 6.5e7,
        damping_ns_per_m: 7.5e4,
    };
}

/// Gives the fastener at a global fastener index (chainage = index × spacing).
pub trait FastenerField {
    /// The fastener at `index`.
    fn fastener(&self, index: i64) -> Fastener;
}

impl<F: Fn(i64) -> Fastener> FastenerField for F {
    fn fastener(&self, index: i64) -> Fastener {
        self(index)
    }
}

/// Nominal node spacing (≥ 6 nodes per bending wavelength at 2.5 kHz); the actual one divides
/// the fastener spacing.
pub const NOMINAL_NODE_SPACING_M: f64 = 0.12;
/// Length of the absorbing layer at each window end.
pub const ABSORBER_LENGTH_M: f64 = 2.0;

/// A moving window of one rail.
#[derive(Debug, Clone)]
pub struct RailSegment {
    dt_s: f64,
    h_m: f64,
    nodes_per_bay: usize,
    spacing_m: f64,
    /// Global index of the fastener at node 0.
    first_fastener: i64,
    w: Vec<f64>,
    vw: Vec<f64>,
    psi: Vec<f64>,
    vpsi: Vec<f64>,
    k: Vec<f64>,
    c: Vec<f64>,
    absorber: Vec<f64>,
    dt_inv_mass: Vec<f64>,
    f_ext: Vec<f64>,
    q: Vec<f64>,
    mom: Vec<f64>,
    kga: f64,
    ei_h: f64,
    dt_inv_rot: f64,
    shifts: u64,
}

/// B-spline weights that spread a point load over 4 nodes (and read the deflection with the
/// same weights). A moving point load on a grid otherwise excites the rail at speed/h.
#[inline]
fn bspline_weights(t: f64) -> [f64; 4] {
    let t2 = t * t;
    let t3 = t2 * t;
    let u = 1.0 - t;
    [
        u * u * u / 6.0,
        (3.0 * t3 - 6.0 * t2 + 4.0) / 6.0,
        (-3.0 * t3 + 3.0 * t2 + 3.0 * t + 1.0) / 6.0,
        t3 / 6.0,
    ]
}

impl RailSegment {
    /// A window of at least `length_m` starting at the fastener at or before `start_m`.
    pub fn new(
        rail: &RailParams,
        fasteners: &impl FastenerField,
        spacing_m: f64,
        start_m: f64,
        length_m: f64,
        dt_s: f64,
    ) -> RailSegment {
        let nodes_per_bay = ((spacing_m / NOMINAL_NODE_SPACING_M).round() as usize).max(2);
        let h_m = spacing_m / nodes_per_bay as f64;
        let bays = (length_m / spacing_m).ceil() as usize;
        let n = bays * nodes_per_bay + 1;
        let first_fastener = (start_m / spacing_m).floor() as i64;
        let m_node = rail.mass_per_m_kg * h_m;
        let mut dt_inv_mass = vec![dt_s / m_node; n];
        dt_inv_mass[0] *= 2.0;
        dt_inv_mass[n - 1] *= 2.0;
        // Absorber: c rises as (depth/len)² to a value that keeps c·dt/m well below 1.
        let c_max = 0.25 * m_node / dt_s;
        let absorber = (0..n)
            .map(|i| {
                let edge = (i.min(n - 1 - i)) as f64 * h_m;
                let depth = (ABSORBER_LENGTH_M - edge).max(0.0) / ABSORBER_LENGTH_M;
                c_max * depth * depth
            })
            .collect();
        let mut seg = RailSegment {
            dt_s,
            h_m,
            nodes_per_bay,
            spacing_m,
            first_fastener,
            w: vec![0.0; n],
            vw: vec![0.0; n],
            psi: vec![0.0; n - 1],
            vpsi: vec![0.0; n - 1],
            k: vec![0.0; n],
            c: vec![0.0; n],
            absorber,
            dt_inv_mass,
            f_ext: vec![0.0; n],
            q: vec![0.0; n + 1],
            mom: vec![0.0; n],
            kga: rail.kga(),
            ei_h: rail.ei() / h_m,
            dt_inv_rot: dt_s / (rail.rho_i() * h_m),
            shifts: 0,
        };
        seg.refresh_supports(fasteners);
        seg
    }

    fn refresh_supports(&mut self, fasteners: &impl FastenerField) {
        for i in 0..self.w.len() {
            let (k, c) = if i % self.nodes_per_bay == 0 {
                let f = fasteners.fastener(self.first_fastener + (i / self.nodes_per_bay) as i64);
                (f.stiffness_n_per_m, f.damping_ns_per_m)
            } else {
                (0.0, 0.0)
            };
            self.k[i] = k;
            self.c[i] = c + self.absorber[i];
        }
    }

    /// Chainage of the first node.
    pub fn start_m(&self) -> f64 {
        self.first_fastener as f64 * self.spacing_m
    }

    /// Chainage of the last node.
    pub fn end_m(&self) -> f64 {
        self.start_m() + (self.w.len() - 1) as f64 * self.h_m
    }

    /// Number of bay shifts so far.
    pub fn shifts(&self) -> u64 {
        self.shifts
    }

    /// Deflection of the nodes (down positive), for inspection.
    pub fn deflection_m(&self) -> &[f64] {
        &self.w
    }

    fn locate(&self, x_m: f64) -> (usize, [f64; 4]) {
        let s = (x_m - self.start_m()) / self.h_m;
        let i = s.floor();
        let base = i as isize - 1;
        debug_assert!(
            base >= 0 && (base as usize + 3) < self.w.len(),
            "load outside rail window"
        );
        let base = base.clamp(0, self.w.len() as isize - 4) as usize;
        (base, bspline_weights(s - i))
    }

    /// Deflection under a point at chainage `x_m` (smoothed like the applied load).
    #[inline]
    pub fn deflection_at(&self, x_m: f64) -> f64 {
        let (b, wt) = self.locate(x_m);
        wt[0] * self.w[b] + wt[1] * self.w[b + 1] + wt[2] * self.w[b + 2] + wt[3] * self.w[b + 3]
    }

    /// Adds a downward point force for the next step.
    #[inline]
    pub fn add_force(&mut self, x_m: f64, force_n: f64) {
        let (b, wt) = self.locate(x_m);
        for (j, w) in wt.iter().enumerate() {
            self.f_ext[b + j] += w * force_n;
        }
    }

    /// Advances one time step with the forces added since the last step, then clears them.
    pub fn step(&mut self) {
        let n = self.w.len();
        let (kga, ei_h, h, dt) = (self.kga, self.ei_h, self.h_m, self.dt_s);
        let inv_h = 1.0 / h;
        // Shear at midpoints into q[1..n]; q[0] = q[n] = 0 are the free ends.
        let q = &mut self.q[..n + 1];
        let (w, psi) = (&self.w[..n], &self.psi[..n - 1]);
        for ((qj, (a, b)), p) in q[1..n]
            .iter_mut()
            .zip(w[..n - 1].iter().zip(&w[1..]))
            .zip(psi)
        {
            *qj = kga * ((b - a) * inv_h - p);
        }
        // Bending moment at nodes; zero at the free ends.
        let mom = &mut self.mom[..n];
        for (m, (a, b)) in mom[1..n - 1]
            .iter_mut()
            .zip(psi[..n - 2].iter().zip(&psi[1..]))
        {
            *m = ei_h * (b - a);
        }
        // Nodes: net shear + loads − support, then position.
        let (w, vw) = (&mut self.w[..n], &mut self.vw[..n]);
        let (k, c, f, dm) = (
            &self.k[..n],
            &self.c[..n],
            &mut self.f_ext[..n],
            &self.dt_inv_mass[..n],
        );
        for i in 0..n {
            let force = q[i + 1] - q[i] + f[i] - k[i] * w[i] - c[i] * vw[i];
            vw[i] += force * dm[i];
            w[i] += dt * vw[i];
            f[i] = 0.0;
        }
        // Rotation at midpoints: moment difference + h·shear, then angle.
        let dt_inv_rot = self.dt_inv_rot;
        let (psi, vpsi) = (&mut self.psi[..n - 1], &mut self.vpsi[..n - 1]);
        for j in 0..n - 1 {
            vpsi[j] += dt_inv_rot * (mom[j + 1] - mom[j] + h * q[j + 1]);
            psi[j] += dt * vpsi[j];
        }
    }

    /// Drops the rear bay and adds a bay at rest in front if the rearmost load point `rear_m`
    /// is more than `margin_m` + one bay inside the window. Returns whether it shifted.
    pub fn follow(&mut self, rear_m: f64, margin_m: f64, fasteners: &impl FastenerField) -> bool {
        if rear_m - self.start_m() < margin_m + self.spacing_m {
            return false;
        }
        let s = self.nodes_per_bay;
        let n = self.w.len();
        for v in [&mut self.w, &mut self.vw] {
            v.copy_within(s.., 0);
            v[n - s..].fill(0.0);
        }
        for v in [&mut self.psi, &mut self.vpsi] {
            v.copy_within(s.., 0);
            v[n - 1 - s..].fill(0.0);
        }
        self.first_fastener += 1;
        self.refresh_supports(fasteners);
        self.shifts += 1;
        true
    }

    /// Relaxes to the static deflection under constant point loads (dynamic relaxation with
    /// near-critical extra damping). Returns the final largest node speed (m/s).
    pub fn relax_static(&mut self, loads: &[(f64, f64)], steps: usize) -> f64 {
        let extra = 0.08 / self.dt_inv_mass[1];
        for c in self.c.iter_mut() {
            *c += extra;
        }
        for _ in 0..steps {
            for &(x, f) in loads {
                self.add_force(x, f);
            }
            self.step();
            for v in self.vpsi.iter_mut() {
                *v *= 0.98;
            }
        }
        for c in self.c.iter_mut() {
            *c -= extra;
        }
        let residual = self.vw.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        self.vw.iter_mut().for_each(|v| *v = 0.0);
        self.vpsi.iter_mut().for_each(|v| *v = 0.0);
        residual
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn healthy(_: i64) -> Fastener {
        Fastener::HEALTHY
    }

    #[test]
    fn timoshenko_pinned_pinned_is_near_the_measured_value() {
        let f = RailParams::rail_60kg().pinned_pinned_hz(0.6);
        // Euler–Bernoulli would give (π/0.6)²·sqrt(EI/m)/2π ≈ 1442 Hz.
        assert!((1000.0..1150.0).contains(&f), "{f}");
    }

    #[test]
    fn bspline_weights_sum_to_one() {
        for t in [0.0, 0.1, 0.5, 0.99] {
            let s: f64 = bspline_weights(t).iter().sum();
            assert!((s - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn shifting_keeps_deflection_in_place() {
        let r = RailParams::rail_60kg();
        let mut seg = RailSegment::new(&r, &healthy, 0.6, 0.0, 12.0, 1.0 / 81920.0);
        seg.relax_static(&[(6.0, 60e3)], 6000);
        let before = seg.deflection_at(6.0);
        assert!(seg.follow(4.2, 2.0, &healthy));
        assert!((seg.start_m() - 0.6).abs() < 1e-12);
        assert!((seg.deflection_at(6.0) - before).abs() < 1e-15);
    }
}
