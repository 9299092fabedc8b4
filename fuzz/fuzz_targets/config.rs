//! The daemon's settings parser on arbitrary text and one arbitrary override: errors, never
//! panics.
#![no_main]

use axlewatch::config::Settings;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|input: &[u8]| {
    let Ok(text) = std::str::from_utf8(input) else {
        return;
    };
    // An optional first line `KEY=value` becomes an environment override.
    let (env, toml) = match text.split_once('\n') {
        Some((first, rest)) if first.starts_with("AXLEWATCH__") => {
            let (k, v) = first.split_once('=').unwrap_or((first, ""));
            (vec![(k.to_string(), v.to_string())], rest)
        }
        _ => (Vec::new(), text),
    };
    let _ = Settings::from_toml_str(toml, "fuzz", Path::new("/etc/axlewatch"), env);
});
