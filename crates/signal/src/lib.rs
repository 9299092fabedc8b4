//! # axlewatch-signal
//!
//! From CAN frames to the windows the classifier sees — the feature contract shared by the
//! daemon and the simulator's training data: [`wps`] (the streaming wavelet power spectrum
//! and the feature settings' hash), [`window`] (distance windows), [`features`] (the chain
//! from frames to located windows) and [`wheel`] (wheel defects, which travel with the car).
#![deny(missing_docs)]

pub mod features;
pub mod wheel;
pub mod window;
pub mod wps;
