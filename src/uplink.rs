//! The uplink to a back office: every journalled track alarm (each revision), vehicle alarm and
//! coverage stretch, published to an MQTT broker at QoS 1 in the order they were journalled,
//! and marked uplinked in the journal only once the broker has acknowledged it.
//!
//! Store and forward: the journal is the queue. A link that is down for hours loses nothing —
//! the records wait in the journal and go when the broker can be reached again, oldest first;
//! one sent but not acknowledged before the link broke is sent again, which a back office
//! recognises by its id and revision (topics and payloads: docs/interfaces.md). One record is
//! in flight at a time: a train raises a few records a minute, and strict order is simpler to
//! trust than throughput it does not need.

use crate::config::UplinkSettings;
use crate::journal::{Journal, JournalError, UplinkKey};
use rumqttc::{AsyncClient, Event, MqttOptions, Outgoing, Packet, QoS};
use std::path::Path;
use std::time::{Duration, Instant};

/// Why the uplink stopped.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum UplinkError {
    /// `uplink.url` is not `mqtt://HOST[:PORT]`.
    #[error("uplink.url {url:?}: {reason}")]
    Url {
        /// As given.
        url: String,
        /// What is wrong.
        reason: String,
    },
    /// The journal could not be read or marked.
    #[error(transparent)]
    Journal(#[from] JournalError),
}

/// The broker named by an `mqtt://HOST[:PORT]` URL (port 1883 when none is given).
pub fn broker_of(url: &str) -> Result<(String, u16), UplinkError> {
    let bad = |reason: &str| UplinkError::Url {
        url: url.to_string(),
        reason: reason.to_string(),
    };
    let rest = url
        .strip_prefix("mqtt://")
        .ok_or_else(|| bad("expected mqtt://HOST[:PORT] (TLS, mqtts://, is not supported yet)"))?;
    let rest = rest.strip_suffix('/').unwrap_or(rest);
    let (host, port) = match rest.rsplit_once(':') {
        Some((h, p)) => (
            h,
            p.parse::<u16>()
                .ok()
                .filter(|p| *p > 0)
                .ok_or_else(|| bad("the port must be a number from 1 to 65535"))?,
        ),
        None => (rest, 1883),
    };
    if host.is_empty() || host.contains('/') {
        return Err(bad("no host"));
    }
    Ok((host.to_string(), port))
}

/// The topic of a record: `{prefix}/{train}/track`, `/vehicle` or `/coverage`.
pub fn topic(s: &UplinkSettings, key: &UplinkKey) -> String {
    format!("{}/{}/{}", s.topic_prefix, s.train, key.target())
}

/// When [`forward`] stops.
pub enum Until {
    /// Once nothing is left to send, or at this instant, whichever comes first (a replay).
    Drained(Instant),
    /// When the shutdown is asked for (the daemon: records are sent as they are journalled).
    Shutdown(crate::shutdown::Shutdown),
}

impl Until {
    fn now(&self) -> bool {
        match self {
            Until::Drained(at) => Instant::now() >= *at,
            Until::Shutdown(s) => s.is_requested(),
        }
    }
}

/// What [`forward`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct UplinkReport {
    /// Records the broker acknowledged (and are marked uplinked).
    pub acknowledged: u64,
    /// Records still waiting in the journal when it stopped.
    pub waiting: u64,
    /// Times the broker could not be reached or the connection broke.
    pub connection_failures: u64,
}

/// A record being published: which, and the packet id the client gave it.
struct InFlight {
    key: UplinkKey,
    pkid: Option<u16>,
}

/// Publishes the journal's records not yet uplinked, one at a time, until `until`.
pub async fn forward(
    s: &UplinkSettings,
    db: &Path,
    until: Until,
) -> Result<UplinkReport, UplinkError> {
    let mut until = until;
    let (host, port) = broker_of(&s.url)?;
    let mut journal = Journal::open(db)?;
    let mut report = UplinkReport::default();
    let mut down_since: Option<Instant> = None;
    'connection: loop {
        let mut options = MqttOptions::new(format!("axlewatch-{}", s.train), &host, port);
        // A persistent session: the broker keeps what it acknowledged across reconnections.
        options
            .set_keep_alive(Duration::from_secs(5))
            .set_clean_session(false);
        let (client, mut events) = AsyncClient::new(options, 8);
        let mut in_flight: Option<InFlight> = None;
        loop {
            if in_flight.is_none() && down_since.is_none() {
                match journal.next_to_uplink()? {
                    Some((key, payload)) => {
                        // The request channel has room (one record at a time): no wait here.
                        if client
                            .publish(topic(s, &key), QoS::AtLeastOnce, false, payload)
                            .await
                            .is_err()
                        {
                            break;
                        }
                        in_flight = Some(InFlight { key, pkid: None });
                    }
                    None if matches!(until, Until::Drained(_)) => break 'connection,
                    None => {}
                }
            }
            if until.now() {
                break 'connection;
            }
            // Returns at least every keep-alive (a ping), so the journal is looked at again;
            // a shutdown drops the connection wherever it is (what is in flight goes again).
            let event = match &mut until {
                Until::Shutdown(stop) => tokio::select! {
                    e = events.poll() => e,
                    () = stop.requested() => break 'connection,
                },
                Until::Drained(_) => events.poll().await,
            };
            match event {
                Ok(Event::Incoming(Packet::ConnAck(_))) => {
                    if let Some(t) = down_since.take() {
                        tracing::info!(
                            url = %s.url,
                            "uplink connected again after {:.0} s",
                            t.elapsed().as_secs_f64()
                        );
                    }
                }
                Ok(Event::Outgoing(Outgoing::Publish(pkid))) => {
                    if let Some(f) = in_flight.as_mut() {
                        f.pkid = Some(pkid);
                    }
                }
                Ok(Event::Incoming(Packet::PubAck(ack))) => {
                    if let Some(f) = in_flight.take_if(|f| f.pkid == Some(ack.pkid)) {
                        journal.mark_uplinked(&f.key)?;
                        report.acknowledged += 1;
                    }
                }
                Ok(_) => {}
                Err(e) => {
                    report.connection_failures += 1;
                    if down_since.is_none() {
                        tracing::warn!(
                            url = %s.url,
                            "uplink: {e}; the records wait in the journal and go when the broker can be reached"
                        );
                        down_since = Some(Instant::now());
                    }
                    break;
                }
            }
        }
        // Anything in flight was not acknowledged: it is still waiting in the journal and goes
        // again on the next connection, which starts afresh.
        let retry = Duration::from_secs_f64(s.retry_s);
        let until_retry = Instant::now() + retry;
        while Instant::now() < until_retry {
            if until.now() {
                break 'connection;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
    report.waiting = journal.waiting_to_uplink()?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn broker_urls_are_read_or_refused_naming_what_is_wrong() {
        assert_eq!(
            broker_of("mqtt://office.example:8883").unwrap(),
            ("office.example".into(), 8883)
        );
        assert_eq!(
            broker_of("mqtt://10.0.0.2").unwrap(),
            ("10.0.0.2".into(), 1883)
        );
        for (url, needle) in [
            ("http://x:1", "expected mqtt://"),
            ("mqtts://x:8883", "TLS"),
            ("mqtt://x:0", "port"),
            ("mqtt://x:port", "port"),
            ("mqtt://", "no host"),
        ] {
            let e = broker_of(url).unwrap_err().to_string();
            assert!(e.contains(needle) && e.contains(url), "{url}: {e}");
        }
    }
}
