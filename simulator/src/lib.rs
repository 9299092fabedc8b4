//! # axlewatch-sim
//!
//! A vertical vehicle–track coupled dynamics simulator: one metro car (7 rigid bodies, 17
//! degrees of freedom) on two Timoshenko rails over discrete fasteners, coupled by nonlinear
//! Hertz contact through a wheel-curvature filter. It produces axle-box accelerations for
//! the ten track service states (TSS1..TSS10) of Yin et al. (2024).
//!
//! ```no_run
//! use axlewatch_sim::{scenario::Scenario, sim::{Simulation, SimOptions}};
//! let s = Scenario::from_file("scenario.toml".as_ref()).unwrap();
//! let mut sim = Simulation::new(&s, &SimOptions::default());
//! while let Some(sample) = sim.next_sample() {
//!     println!("{} {}", sample.chainage_m, sample.accel_mps2[0]);
//! }
//! ```
#![deny(missing_docs)]
// Numerical kernels index several parallel arrays by the same node or DOF; iterator chains
// over four zipped slices would hide the equations.
#![allow(clippy::needless_range_loop)]

pub mod dataset;
pub mod faults;
pub mod geo;
pub mod profile;
pub mod rail;
pub mod random_line;
pub mod register;
pub mod render;
pub mod scenario;
pub mod sensor;
pub mod sim;
pub mod spectral;
pub mod truth;
pub mod validation;
pub mod vehicle;
