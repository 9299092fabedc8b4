//! Checks of the track model: static deflection against the Winkler beam and a discrete
//! support, the missing fastener, the wheel load, the receptance's resonances against the
//! published ranges, and the P2 force against Jenkins' formula.

use super::*;

/// Rail deflection under a static point load vs the continuously supported (Winkler) beam
/// hand calculation w = Pβ/(2s), β = (s/4EI)^¼, s = k_pad/spacing.
pub fn static_deflection() -> Vec<Check> {
    let rail = RailParams::rail_60kg();
    let p = VehicleParams::metro_b(crate::scenario::Payload::Aw2).static_wheel_load_n();
    let s = Fastener::HEALTHY.stiffness_n_per_m / STATIC_BAY_M;
    let beta = (s / (4.0 * rail.ei())).powf(0.25);
    let hand = p * beta / (2.0 * s);
    // Fasteners sit at multiples of 0.6 m: 20.4 m is one, 20.1 m the middle of a bay.
    [("midspan", 20.1), ("above a fastener", 20.4)]
        .into_iter()
        .map(|(label, x)| {
            rel_check(
                &format!("static_deflection_{}", label.replace(' ', "_")),
                &format!("rail deflection under the static wheel load ({label})"),
                simulated_static_deflection_m(&[], x, p) * 1e3,
                hand * 1e3,
                "mm",
                0.10,
                "hand calculation, beam on continuous elastic foundation (Zimmermann/Winkler)",
            )
        })
        .collect()
}

/// Rail the static checks load: 68 bays of 0.6 m, fastener i at i·0.6 m, i = 0..=68.
const STATIC_RAIL_M: f64 = 40.8;
const STATIC_BAY_M: f64 = 0.6;

/// The simulator's static rail deflection at `x_m` under `load_n` there, on the static
/// checks' rail with the fasteners in `missing` removed.
fn simulated_static_deflection_m(missing: &[i64], x_m: f64, load_n: f64) -> f64 {
    let rail = RailParams::rail_60kg();
    let fasteners = |i: i64| {
        if missing.contains(&i) {
            Fastener {
                stiffness_n_per_m: 0.0,
                damping_ns_per_m: 0.0,
            }
        } else {
            Fastener::HEALTHY
        }
    };
    let mut seg = RailSegment::new(&rail, &fasteners, STATIC_BAY_M, 0.0, STATIC_RAIL_M, DT_S);
    seg.relax_static(&[(x_m, load_n)], 20_000);
    seg.deflection_at(x_m)
}

/// Exact static deflection under a point load of a free-ended Timoshenko beam on discrete
/// springs (`supports`: position and stiffness), by the direct stiffness method: the
/// two-node Timoshenko element (Przemieniecki, *Theory of Matrix Structural Analysis*, 1968)
/// is exact for loads at its nodes, so nodes at the supports and the load make the solution
/// exact. Independent of the simulator's finite differences and dynamic relaxation.
pub fn discrete_support_deflection_m(
    rail: &RailParams,
    supports: &[(f64, f64)],
    (load_x_m, load_n): (f64, f64),
) -> f64 {
    let mut xs: Vec<f64> = supports.iter().map(|s| s.0).collect();
    xs.push(load_x_m);
    xs.sort_by(f64::total_cmp);
    xs.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    let node = |x: f64| {
        xs.iter()
            .position(|v| (v - x).abs() < 1e-9)
            .expect("every support and the load is a node")
    };
    let dof = 2 * xs.len();
    let mut k = vec![vec![0.0; dof]; dof];
    let (ei, kga) = (rail.ei(), rail.kga());
    for e in 0..xs.len() - 1 {
        let l = xs[e + 1] - xs[e];
        let phi = 12.0 * ei / (kga * l * l);
        let c = ei / (l * l * l * (1.0 + phi));
        let ke = [
            [12.0, 6.0 * l, -12.0, 6.0 * l],
            [6.0 * l, (4.0 + phi) * l * l, -6.0 * l, (2.0 - phi) * l * l],
            [-12.0, -6.0 * l, 12.0, -6.0 * l],
            [6.0 * l, (2.0 - phi) * l * l, -6.0 * l, (4.0 + phi) * l * l],
        ];
        for (a, row) in ke.iter().enumerate() {
            for (b, v) in row.iter().enumerate() {
                k[2 * e + a][2 * e + b] += c * v;
            }
        }
    }
    for &(x, stiffness) in supports {
        let i = node(x);
        k[2 * i][2 * i] += stiffness;
    }
    let mut f = vec![0.0; dof];
    let loaded = 2 * node(load_x_m);
    f[loaded] = load_n;
    // Gaussian elimination with partial pivoting: a few hundred unknowns at most.
    for c in 0..dof {
        let p = (c..dof)
            .max_by(|a, b| k[*a][c].abs().total_cmp(&k[*b][c].abs()))
            .expect("non-empty");
        k.swap(c, p);
        f.swap(c, p);
        for r in c + 1..dof {
            let m = k[r][c] / k[c][c];
            if m != 0.0 {
                for j in c..dof {
                    k[r][j] -= m * k[c][j];
                }
                f[r] -= m * f[c];
            }
        }
    }
    let mut u = vec![0.0; dof];
    for r in (0..dof).rev() {
        let s: f64 = (r + 1..dof).map(|j| k[r][j] * u[j]).sum();
        u[r] = (f[r] - s) / k[r][r];
    }
    u[loaded]
}

/// The fastener defect's mechanics: static rail deflection on healthy track and over one, two
/// and three missing fasteners vs the exact solution of a Timoshenko beam on discrete
/// springs ([`discrete_support_deflection_m`]). ±5%, as for the analytic pinned-pinned
/// frequency: the simulator's rail is finite differences with a node every 0.1 m.
pub fn missing_fastener_deflection() -> Vec<Check> {
    let rail = RailParams::rail_60kg();
    let p = VehicleParams::metro_b(crate::scenario::Payload::Aw2).static_wheel_load_n();
    let k = Fastener::HEALTHY.stiffness_n_per_m;
    let cases: [(&str, &str, &[i64], f64); 5] = [
        (
            "healthy_above",
            "healthy track, above a fastener",
            &[],
            20.4,
        ),
        ("healthy_midspan", "healthy track, midspan", &[], 20.7),
        ("one_missing", "one missing fastener, above it", &[34], 20.4),
        (
            "two_missing",
            "two missing fasteners, mid-gap",
            &[34, 35],
            20.7,
        ),
        (
            "three_missing",
            "three missing, above the middle one",
            &[33, 34, 35],
            20.4,
        ),
    ];
    cases
        .into_iter()
        .map(|(name, what, missing, x)| {
            let bays = (STATIC_RAIL_M / STATIC_BAY_M).round() as i64;
            let supports: Vec<(f64, f64)> = (0..=bays)
                .filter(|j| !missing.contains(j))
                .map(|j| (j as f64 * STATIC_BAY_M, k))
                .collect();
            rel_check(
                &format!("deflection_{name}"),
                &format!("static rail deflection under the wheel load, {what}"),
                simulated_static_deflection_m(missing, x, p) * 1e3,
                discrete_support_deflection_m(&rail, &supports, (x, p)) * 1e3,
                "mm",
                0.05,
                "exact Timoshenko beam on discrete springs (direct stiffness method)",
            )
        })
        .collect()
}

/// Mean wheel–rail force on smooth track vs the static wheel load from the masses.
pub fn static_wheel_load() -> Check {
    let sc = check_scenario(30.0, 5.0, "none", "");
    let mut sim = Simulation::new(&sc, &SimOptions::default());
    let (mut sum, mut n) = (0.0, 0);
    while !sim.finished() {
        sim.step();
        if sim.chainage_m() > 10.0 {
            sum += sim.contact_force_n(0, 0);
            n += 1;
        }
    }
    let veh = sim.vehicle();
    let hand = (veh.car_body_mass_kg / 8.0 + veh.bogie_mass_kg / 4.0 + veh.wheelset_mass_kg / 2.0)
        * 9.80665;
    rel_check(
        "static_wheel_load",
        "mean contact force, axle 1 left, smooth track at 5 m/s",
        sum / n as f64 / 1e3,
        hand / 1e3,
        "kN",
        0.01,
        "hand calculation (car body/8 + bogie/4 + wheelset/2)·g",
    )
}

// ---------------------------------------------------------------- receptance

/// Point receptance of a stationary 40.8 m rail at chainage `x_m`, from an impulse, at the
/// given frequencies. `damping_scale` scales the pad damping.
pub fn receptance(x_m: f64, damping_scale: f64, freqs_hz: &[f64]) -> Vec<(f64, f64)> {
    let rail = RailParams::rail_60kg();
    let fast = move |_: i64| Fastener {
        stiffness_n_per_m: Fastener::HEALTHY.stiffness_n_per_m,
        damping_ns_per_m: Fastener::HEALTHY.damping_ns_per_m * damping_scale,
    };
    let mut seg = RailSegment::new(&rail, &fast, 0.6, 0.0, 40.8, DT_S);
    let pulse_steps = 8; // 0.13 ms Hann pulse: flat spectrum to well beyond 2.5 kHz
    let n = (0.4 / DT_S) as usize;
    let mut force = vec![0.0; n];
    let mut defl = vec![0.0; n];
    for i in 0..n {
        let f = if i < pulse_steps {
            1e3 * (0.5 - 0.5 * (2.0 * PI * (i as f64 + 0.5) / pulse_steps as f64).cos())
        } else {
            0.0
        };
        force[i] = f;
        seg.add_force(x_m, f);
        seg.step();
        defl[i] = seg.deflection_at(x_m);
    }
    let fs = 1.0 / DT_S;
    freqs_hz
        .iter()
        .map(|&f| {
            let (wr, wi) = dft_at(&defl, fs, f);
            let (fr, fi) = dft_at(&force, fs, f);
            // The displacement after step i belongs to time i+1: undo that half-step phase.
            let ph = 2.0 * PI * f * DT_S;
            let (wr, wi) = (wr * ph.cos() - wi * ph.sin(), wr * ph.sin() + wi * ph.cos());
            let d = fr * fr + fi * fi;
            ((wr * fr + wi * fi) / d, (wi * fr - wr * fi) / d)
        })
        .collect()
}

fn peak_of(x_m: f64, damping_scale: f64, lo: f64, hi: f64, step: f64) -> f64 {
    let freqs: Vec<f64> = (0..=((hi - lo) / step) as usize)
        .map(|i| lo + i as f64 * step)
        .collect();
    let r = receptance(x_m, damping_scale, &freqs);
    let (mut best, mut fbest) = (0.0, lo);
    for (f, (re, im)) in freqs.iter().zip(r) {
        let m = re.hypot(im);
        if m > best {
            best = m;
            fbest = *f;
        }
    }
    fbest
}

/// Pinned-pinned and rail-on-pad resonances of the track model.
pub fn track_resonances() -> Vec<Check> {
    let rail = RailParams::rail_60kg();
    // Light pad damping (10%) so the resonance peaks are sharp enough to locate.
    let pp = peak_of(20.1, 0.1, 700.0, 1500.0, 2.0);
    let pp_analytic = rail.pinned_pinned_hz(0.6);
    let rp = peak_of(20.4, 0.1, 100.0, 500.0, 1.0);
    let rp_analytic =
        (Fastener::HEALTHY.stiffness_n_per_m / (rail.mass_per_m_kg * 0.6)).sqrt() / (2.0 * PI);
    vec![
        rel_check(
            "pinned_pinned_analytic",
            "midspan receptance peak (pinned-pinned resonance)",
            pp,
            pp_analytic,
            "Hz",
            0.05,
            "analytic first mode of a simply supported Timoshenko span of 0.6 m",
        ),
        rel_check(
            "pinned_pinned_published",
            "midspan receptance peak (pinned-pinned resonance)",
            pp,
            1050.0,
            "Hz",
            0.10,
            "1050 Hz vertical pinned-pinned in a metro track FE model (extrica 21354)",
        ),
        rel_check(
            "rail_on_pad",
            "receptance peak above a fastener (rail bouncing on the pads)",
            rp,
            rp_analytic,
            "Hz",
            0.10,
            "analytic sqrt(k_pad/(m·spacing))/2π of the rail on a continuous foundation",
        ),
    ]
}

/// Effective track stiffness, mass and damping at a wheel (Kt, Mt, Ct), identified from the
/// model's own receptance between 10 and 150 Hz as 1/α = Kt − Mt·ω² + iω·Ct.
pub fn effective_track() -> (f64, f64, f64) {
    let freqs: Vec<f64> = (1..=15).map(|i| 10.0 * i as f64).collect();
    let r = receptance(20.1, 1.0, &freqs);
    let mut pts = Vec::new();
    let mut ct = 0.0;
    for (f, (re, im)) in freqs.iter().zip(&r) {
        let d = re * re + im * im;
        let (dr, di) = (re / d, -im / d);
        let w = 2.0 * PI * f;
        pts.push((w * w, dr));
        ct += di / w;
    }
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let slope = sxy / sxx;
    (my - slope * mx, -slope, ct / n)
}

// ---------------------------------------------------------------- Jenkins

/// Jenkins' P2 force of a dipped joint with total angle `two_alpha` at `speed_mps`.
pub fn jenkins_p2(
    p0: f64,
    two_alpha: f64,
    speed_mps: f64,
    mu: f64,
    kt: f64,
    mt: f64,
    ct: f64,
) -> f64 {
    p0 + two_alpha
        * speed_mps
        * (mu / (mu + mt)).sqrt()
        * (1.0 - PI * ct / (4.0 * (kt * (mu + mt)).sqrt()))
        * (kt * mu).sqrt()
}

/// Simulated P2 (low-passed peak contact force) at a V-shaped dipped joint vs Jenkins.
pub fn jenkins_checks() -> Vec<Check> {
    let (kt, mt, ct) = effective_track();
    let veh = VehicleParams::metro_b(crate::scenario::Payload::Aw2);
    let mu = veh.wheelset_mass_kg / 2.0;
    let f2 = (kt / (mu + mt)).sqrt() / (2.0 * PI);
    // V dip 1.0 m long, 2.5 mm deep: flank slope 0.005, total angle 2α = 0.01 rad.
    let (len_mm, depth_mm) = (1000.0, 2.5);
    let two_alpha = 2.0 * depth_mm / (len_mm / 2.0);
    let mut out = Vec::new();
    for v in [10.0, 15.0, 20.0, 25.0] {
        let sc = check_scenario(
            60.0,
            v,
            "none",
            &format!(
                "[[defect]]\nkind = \"joint\"\nat_m = 30.0\nrail = \"both\"\nlength_mm = {len_mm}\n\
                 depth_mm = {depth_mm}\ngap_mm = 0.0\nshape = \"vee\"\n"
            ),
        );
        let mut sim = Simulation::new(&sc, &SimOptions::default());
        let mut force = Vec::new();
        while !sim.finished() && sim.chainage_m() < 33.0 {
            sim.step();
            if sim.chainage_m() > 27.0 {
                force.push(sim.contact_force_n(0, 0));
            }
        }
        let fs = 1.0 / sim.dt_s();
        // P2 is the force at the wheel-on-track resonance f2; remove P1 (≥ 300 Hz) with a
        // zero-phase low-pass at 2·f2.
        let lp = filtfilt(Biquad::lowpass(2.0 * f2, fs), &force);
        let p2 = lp.iter().cloned().fold(f64::MIN, f64::max);
        let formula = jenkins_p2(sim.static_wheel_load_n(), two_alpha, v, mu, kt, mt, ct);
        out.push(rel_check(
            &format!("jenkins_p2_{v:.0}mps"),
            &format!("peak P2 force at a 2α = {two_alpha} rad dipped joint, {v} m/s"),
            p2 / 1e3,
            formula / 1e3,
            "kN",
            0.25,
            &format!(
                "Jenkins et al. 1974 formula with Kt = {:.3e} N/m, Mt = {:.0} kg, Ct = {:.3e} N·s/m identified from this track model",
                kt, mt, ct
            ),
        ));
    }
    out
}
