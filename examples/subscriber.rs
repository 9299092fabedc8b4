//! Receive axlewatch alarms over iceoryx2, woken by the alarm event (no polling).
//!
//!     cargo run --release --example subscriber -- [SERVICE] [BUFFER] [IDLE_S] [ROOT_PATH]
//!
//! Prints one JSON line per alarm. The service settings come from `axlewatch::bus`, the same
//! code the daemon opens them with; BUFFER must be the daemon's `iceoryx2.subscriber_buffer`,
//! ROOT_PATH its `iceoryx2.root_path` (empty or absent: iceoryx2's own).

use axlewatch::bus::{self, text, ServiceSettings};
use std::time::{Duration, Instant};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let service = args.next().unwrap_or_else(|| "axlewatch/alarms".into());
    let buffer: usize = args.next().map_or(Ok(1024), |b| b.parse())?;
    let idle_s: f64 = args.next().map_or(Ok(0.0), |b| b.parse())?;
    let root_path = args.next().unwrap_or_default();
    let settings = ServiceSettings {
        alarm_service: service,
        status_service: "axlewatch/status".into(),
        vehicle_service: "axlewatch/vehicle".into(),
        subscriber_buffer: buffer,
        root_path,
    };
    let node = bus::node("axlewatch-example-subscriber", &settings.root_path)?;
    let sub = bus::alarm_service(&node, &settings)?
        .subscriber_builder()
        .buffer_size(buffer)
        .create()?;
    let listener = bus::alarm_event(&node, &settings)?
        .listener_builder()
        .create()?;
    eprintln!("subscribed to {}", settings.alarm_service);
    let mut last = None::<Instant>;
    let mut n = 0u64;
    loop {
        while let Some(s) = sub.receive()? {
            let a = s.payload();
            n += 1;
            last = Some(Instant::now());
            println!(
                "{}",
                serde_json::json!({
                    "id": text(&a.id), "time_s": a.time_s, "chainage_m": a.chainage_m,
                    "lat": a.lat, "lon": a.lon, "rail": if a.rail == 0 { "left" } else { "right" },
                    "tss": a.tss, "confidence": a.confidence, "confirmations": a.confirmations,
                    "model": text(&a.model),
                })
            );
        }
        if idle_s > 0.0 && last.is_some_and(|t| t.elapsed().as_secs_f64() > idle_s) {
            break;
        }
        listener.timed_wait(|_| {}, Duration::from_millis(200))?;
        if node.wait(Duration::ZERO).is_err() {
            break;
        }
    }
    eprintln!("received {n} alarms");
    Ok(())
}
