//! # axlewatch-position
//!
//! Where the train is, from its own sensors and the track map: [`position`] (sensor clocks,
//! odometry and GNSS fused into a chainage with an uncertainty), [`axle_lag`] (the
//! odometer's scale from the axle spacing), [`route`] (the track map and its asset
//! register) and [`placement`] (the run on the map from every fix).
#![deny(missing_docs)]

pub mod axle_lag;
pub mod placement;
pub mod position;
pub mod route;
