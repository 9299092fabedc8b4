//! What the wheel monitor sees, block by block and channel by channel, on a scenario:
//! `cargo run --release -p axlewatch-sim --example wheel_probe -- SCENARIO.toml`.

use axlewatch_signal::features::{FeatureExtractor, VehicleGeometry};
use axlewatch_signal::window::WindowRules;
use axlewatch_signal::wps::FeatureConfig;
use axlewatch_sim::geo::route_of_track;
use axlewatch_sim::render::{Renderer, SensorErrors};
use axlewatch_sim::scenario::Scenario;

fn main() -> anyhow::Result<()> {
    let path = std::env::args().nth(1).expect("a scenario file");
    let sc = Scenario::from_file(path.as_ref())?;
    let route = route_of_track(&sc.track)?;
    let mut r = Renderer::new(&sc, route, SensorErrors::default(), "can0");
    let cfg = FeatureConfig::default();
    let mut ex = FeatureExtractor::new(&cfg, WindowRules::default(), VehicleGeometry::default());
    ex.watch_wheels("probe");
    let mut blocks = 0;
    while let Some(rec) = r.next_record() {
        ex.push(&rec);
        for a in ex.take_vehicle_alarms() {
            println!("ALARM {}", serde_json::to_string(&a)?);
        }
        let m = ex.wheel_monitor().expect("watching");
        if m.blocks >= blocks + 8 {
            blocks = m.blocks;
            let line: Vec<String> = m
                .latest()
                .iter()
                .map(|s| {
                    s.map_or("-".into(), |s| {
                        format!(
                            "{:.2}/{:.2} c{:.3} n{} t{:.2}",
                            s.coherence,
                            s.envelope_coherence,
                            s.circumference_m,
                            s.order,
                            s.tonal_share
                        )
                    })
                })
                .collect();
            println!("{}", line.join(" | "));
        }
    }
    ex.finish();
    Ok(())
}
