//! The scenario parser and validator on arbitrary text: errors, never panics; an accepted
//! scenario must be usable (its speed profile positive and finite everywhere on the track).
#![no_main]

use axlewatch_sim::scenario::Scenario;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|input: &[u8]| {
    let Ok(text) = std::str::from_utf8(input) else {
        return;
    };
    if let Ok(s) = Scenario::from_toml_str(text, "fuzz") {
        let len = s.track.length_m;
        for i in 0..=16 {
            let v = s.speed_at(len * i as f64 / 16.0);
            assert!(v.is_finite() && v > 0.0, "accepted scenario has speed {v}");
        }
    }
});
