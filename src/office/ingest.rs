//! Records from the broker into the database. The office subscribes at QoS 1 with a
//! persistent session and acknowledges a message only once it is committed: a broker keeps
//! what arrives while the office is down, and one the office took but had not committed when
//! it died (`kill -9`) comes again. Stored by train and id, a message received twice is
//! counted once.

use super::store::{Store, StoreError, Stored};
use super::OfficeSettings;
use crate::alarm::Record;
use crate::shutdown::Shutdown;
use rumqttc::{AsyncClient, Event, MqttOptions, Packet, QoS};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Why ingesting stopped.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IngestError {
    /// `office.broker` is not a broker URL.
    #[error(transparent)]
    Broker(#[from] crate::uplink::UplinkError),
    /// The database failed (what was not committed is not acknowledged: it comes again).
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// What ingesting has done so far.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct IngestReport {
    /// Whether the broker is connected now.
    pub connected: bool,
    /// Messages received.
    pub received: u64,
    /// Records new to the database.
    pub new: u64,
    /// Later revisions of track alarms.
    pub revised: u64,
    /// Records already there (sent again after a lost acknowledgement).
    pub duplicates: u64,
    /// Messages that were not a record of their topic (kept in the `rejected` table).
    pub rejected: u64,
}

/// A message's train and record, or why it is not one.
pub fn record_of(prefix: &str, topic: &str, payload: &[u8]) -> Result<(String, Record), String> {
    let rest = topic
        .strip_prefix(prefix)
        .and_then(|r| r.strip_prefix('/'))
        .ok_or_else(|| format!("topic {topic:?} is not under {prefix:?}"))?;
    let (train, kind) = rest
        .split_once('/')
        .filter(|(t, k)| !t.is_empty() && !k.contains('/'))
        .ok_or_else(|| format!("topic {topic:?} is not {prefix}/TRAIN/KIND"))?;
    let record: Record = serde_json::from_slice(payload)
        .map_err(|e| format!("payload on {topic:?} is not an alarm record: {e}"))?;
    let target = match record {
        Record::Track(_) => "track",
        Record::Vehicle(_) => "vehicle",
        Record::Coverage(_) => "coverage",
    };
    if target != kind {
        return Err(format!(
            "payload on {topic:?} is a {target} record, not a {kind} one"
        ));
    }
    Ok((train.to_string(), record))
}

/// Subscribes to every train's records and stores them until the shutdown, over TLS with
/// `tls` (`s.tls_files()`, read by the caller). Runs on a multi-threaded runtime: the
/// database's calls block (`block_in_place`).
pub async fn ingest(
    s: &OfficeSettings,
    tls: Option<rumqttc::TlsConfiguration>,
    store: &mut Store,
    report: Arc<Mutex<IngestReport>>,
    mut stop: Shutdown,
) -> Result<(), IngestError> {
    let broker = crate::uplink::broker_of(&s.broker)?;
    let mut options = MqttOptions::new(&s.client_id, broker.host.as_str(), broker.port);
    if let Some(tls) = tls {
        options.set_transport(rumqttc::Transport::tls_with_config(tls));
    }
    options
        .set_clean_session(false)
        .set_manual_acks(true)
        .set_keep_alive(Duration::from_secs(5));
    let (client, mut events) = AsyncClient::new(options, 256);
    let topics: Vec<String> = ["track", "vehicle", "coverage"]
        .iter()
        .map(|k| format!("{}/+/{k}", s.topic_prefix))
        .collect();
    let set = |f: &dyn Fn(&mut IngestReport)| f(&mut report.lock().expect("report lock"));
    let mut was_down = false;
    loop {
        let event = tokio::select! {
            e = events.poll() => e,
            () = stop.requested() => break,
        };
        match event {
            Ok(Event::Incoming(Packet::ConnAck(_))) => {
                if was_down {
                    tracing::info!(broker = %s.broker, "broker reached again");
                } else {
                    tracing::info!(broker = %s.broker, "connected");
                }
                was_down = false;
                set(&|r| r.connected = true);
                // Again at every connection: a broker that lost its state (restarted without
                // persistence) knows no subscription.
                for t in &topics {
                    // Queued to the event loop, which sends it at its next poll.
                    let _ = client.try_subscribe(t.as_str(), QoS::AtLeastOnce);
                }
            }
            Ok(Event::Incoming(Packet::Publish(p))) => {
                let _span = tracing::info_span!("ingest", topic = %p.topic).entered();
                let stored = tokio::task::block_in_place(|| {
                    match record_of(&s.topic_prefix, &p.topic, &p.payload) {
                        Ok((train, record)) => store.put(&train, &record).map(Some),
                        Err(why) => {
                            tracing::warn!("refused: {why}");
                            store.reject(&p.topic, &why, &p.payload).map(|()| None)
                        }
                    }
                })?;
                set(&|r| {
                    r.received += 1;
                    match stored {
                        Some(Stored::New) => r.new += 1,
                        Some(Stored::Revised) => r.revised += 1,
                        Some(Stored::Duplicate) => r.duplicates += 1,
                        None => r.rejected += 1,
                    }
                });
                // Committed: now the broker may forget it.
                let _ = client.try_ack(&p);
            }
            Ok(_) => {}
            Err(e) => {
                if !was_down {
                    tracing::warn!(broker = %s.broker, "broker not reachable: {e}; trying again every {} s", s.retry_s);
                }
                was_down = true;
                set(&|r| r.connected = false);
                tokio::select! {
                    () = tokio::time::sleep(Duration::from_secs_f64(s.retry_s)) => {}
                    () = stop.requested() => break,
                }
            }
        }
    }
    let _ = client.try_disconnect();
    // Let the disconnect and the last acknowledgements go.
    let _ = tokio::time::timeout(Duration::from_millis(500), async {
        while events.poll().await.is_ok() {}
    })
    .await;
    set(&|r| r.connected = false);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_message_is_a_record_of_its_topics_train_and_kind_or_refused_saying_why() {
        let a = crate::alarm::Alarm::for_test("r:L:1", 10.0);
        let track = serde_json::to_vec(&Record::Track(a)).unwrap();
        let (train, r) = record_of("axlewatch/v1", "axlewatch/v1/T7/track", &track).unwrap();
        assert_eq!(train, "T7");
        assert!(matches!(r, Record::Track(_)));
        for (topic, payload, why) in [
            ("other/v1/T7/track", &track[..], "not under"),
            ("axlewatch/v1/T7", &track[..], "TRAIN/KIND"),
            ("axlewatch/v1/T7/x/track", &track[..], "TRAIN/KIND"),
            (
                "axlewatch/v1/T7/coverage",
                &track[..],
                "a track record, not a coverage one",
            ),
            (
                "axlewatch/v1/T7/track",
                b"{\"target\":\"track\"}",
                "not an alarm record",
            ),
        ] {
            let e = record_of("axlewatch/v1", topic, payload).unwrap_err();
            assert!(e.contains(why), "{topic}: {e}");
        }
    }
}
