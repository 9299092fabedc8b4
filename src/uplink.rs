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
use rumqttc::{
    AsyncClient, Event, MqttOptions, Outgoing, Packet, QoS, TlsConfiguration, Transport,
};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Why the uplink stopped.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum UplinkError {
    /// `uplink.url` is not `mqtt://HOST[:PORT]` or `mqtts://HOST[:PORT]`.
    #[error("uplink.url {url:?}: {reason}")]
    Url {
        /// As given.
        url: String,
        /// What is wrong.
        reason: String,
    },
    /// A TLS file could not be read, or holds no PEM.
    #[error("{key} {path:?}: {reason}")]
    TlsFile {
        /// Its setting.
        key: &'static str,
        /// As given.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The journal could not be read or marked.
    #[error(transparent)]
    Journal(#[from] JournalError),
}

/// Where a broker is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Broker {
    /// Host name or address.
    pub host: String,
    /// TCP port.
    pub port: u16,
    /// `mqtts://`: TLS.
    pub tls: bool,
}

/// The broker named by an `mqtt://HOST[:PORT]` URL (port 1883 when none is given) or an
/// `mqtts://HOST[:PORT]` one (TLS, 8883).
pub fn broker_of(url: &str) -> Result<Broker, UplinkError> {
    let bad = |reason: &str| UplinkError::Url {
        url: url.to_string(),
        reason: reason.to_string(),
    };
    let (rest, tls) = match (url.strip_prefix("mqtt://"), url.strip_prefix("mqtts://")) {
        (Some(r), _) => (r, false),
        (_, Some(r)) => (r, true),
        _ => {
            return Err(bad(
                "expected mqtt://HOST[:PORT], or mqtts://HOST[:PORT] for TLS",
            ))
        }
    };
    let rest = rest.strip_suffix('/').unwrap_or(rest);
    let (host, port) = match rest.rsplit_once(':') {
        Some((h, p)) => (
            h,
            p.parse::<u16>()
                .ok()
                .filter(|p| *p > 0)
                .ok_or_else(|| bad("the port must be a number from 1 to 65535"))?,
        ),
        None => (rest, if tls { 8883 } else { 1883 }),
    };
    if host.is_empty() || host.contains('/') {
        return Err(bad("no host"));
    }
    Ok(Broker {
        host: host.to_string(),
        port,
        tls,
    })
}

/// The TLS files of a connection to a broker, with the names of their settings.
#[derive(Debug, Clone, Copy)]
pub struct TlsFiles<'a> {
    /// `TABLE.ca_file`, `TABLE.cert_file`, `TABLE.key_file`.
    pub keys: [&'static str; 3],
    /// The certificate authority (PEM) the broker's certificate must be signed by, the
    /// client's certificate and its key (both or neither); empty: not given.
    pub paths: [&'a Path; 3],
}

impl TlsFiles<'_> {
    /// Whether the broker of `url` (its setting `url_key`) is TLS, the files being right for
    /// it: an authority for `mqtts://`, none for `mqtt://`, a certificate with its key; else
    /// the first value that is not, as (key, value, why).
    pub fn check(
        &self,
        url_key: &'static str,
        url: &str,
    ) -> Result<bool, (&'static str, String, String)> {
        let tls = match broker_of(url) {
            Err(UplinkError::Url { reason, .. }) => {
                return Err((url_key, format!("{url:?}"), reason))
            }
            Err(e) => return Err((url_key, format!("{url:?}"), e.to_string())),
            Ok(b) => b.tls,
        };
        let [ca, cert, key] = self.paths;
        let given = |p: &Path| !p.as_os_str().is_empty();
        if tls && !given(ca) {
            return Err((
                self.keys[0],
                "\"\"".into(),
                format!(
                    "{url} is TLS: name the certificate authority the broker's certificate is signed by"
                ),
            ));
        }
        if let (false, Some((k, p))) = (
            tls,
            self.keys.iter().zip(self.paths).find(|(_, p)| given(p)),
        ) {
            return Err((
                k,
                format!("{:?}", p.display().to_string()),
                format!("a TLS file for {url}: use mqtts:// for TLS"),
            ));
        }
        if given(cert) != given(key) {
            return Err((
                self.keys[1],
                format!("{:?}", cert.display().to_string()),
                "a client certificate needs its key_file, and a key_file its cert_file".into(),
            ));
        }
        Ok(tls)
    }

    /// The TLS settings, the files read now so that a missing one is named at the start
    /// rather than as a failed connection every `retry_s`.
    pub fn read(&self) -> Result<TlsConfiguration, UplinkError> {
        let read = |i: usize| {
            let (key, path) = (self.keys[i], self.paths[i]);
            let bad = |reason: String| UplinkError::TlsFile {
                key,
                path: path.to_path_buf(),
                reason,
            };
            let bytes = std::fs::read(path).map_err(|e| bad(format!("cannot read it: {e}")))?;
            if !bytes.windows(11).any(|w| w == b"-----BEGIN ") {
                return Err(bad("no PEM in it (-----BEGIN …)".into()));
            }
            Ok(bytes)
        };
        let ca = read(0)?;
        let client_auth = if self.paths[1].as_os_str().is_empty() {
            None
        } else {
            Some((read(1)?, read(2)?))
        };
        Ok(TlsConfiguration::Simple {
            ca,
            alpn: None,
            client_auth,
        })
    }
}

/// The topic of a record: `{prefix}/{train}/track`, `/vehicle` or `/coverage`.
pub fn topic(s: &UplinkSettings, key: &UplinkKey) -> String {
    format!("{}/{}/{}", s.topic_prefix, s.train, key.target())
}

/// When [`forward`] stops.
pub enum Until {
    /// Once nothing is left to send, at this instant, or when the shutdown is asked for,
    /// whichever comes first (a replay, `axlewatch uplink`, the daemon's last records).
    Drained(Instant, Option<crate::shutdown::Shutdown>),
    /// When the shutdown is asked for (the daemon: records are sent as they are journalled).
    Shutdown(crate::shutdown::Shutdown),
}

impl Until {
    fn now(&self) -> bool {
        match self {
            Until::Drained(at, stop) => {
                Instant::now() >= *at || stop.as_ref().is_some_and(|s| s.is_requested())
            }
            Until::Shutdown(s) => s.is_requested(),
        }
    }

    /// Completes when it is time to stop (never, for a drain, before its deadline).
    async fn reached(&mut self) {
        match self {
            Until::Drained(at, stop) => {
                let deadline = tokio::time::sleep_until((*at).into());
                match stop {
                    Some(s) => tokio::select! { () = deadline => {}, () = s.requested() => {} },
                    None => deadline.await,
                }
            }
            Until::Shutdown(s) => s.requested().await,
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

/// The MQTT client id of the train's daemon; `axlewatch uplink` and `replay --uplink` add
/// their process id, so that they never take the daemon's session over (a broker drops the
/// older of two connections with one id).
pub fn client_id(s: &UplinkSettings, daemon: bool) -> String {
    if daemon {
        format!("axlewatch-{}", s.train)
    } else {
        format!("axlewatch-{}-{}", s.train, std::process::id())
    }
}

/// Publishes the journal's records not yet uplinked, one at a time, until `until`, as MQTT
/// client `client_id`. For the daemon (`Until::Shutdown`) a journal that cannot be read for
/// a moment is tried again after `retry_s`; a drain stops with the error.
pub async fn forward(
    s: &UplinkSettings,
    db: &Path,
    client_id: &str,
    mut until: Until,
) -> Result<UplinkReport, UplinkError> {
    let broker = broker_of(&s.url)?;
    let tls = broker.tls.then(|| s.tls_files().read()).transpose()?;
    let mut journal = Journal::open(db)?;
    let mut report = UplinkReport::default();
    loop {
        match connections(
            s,
            &broker,
            tls.as_ref(),
            client_id,
            &mut journal,
            &mut until,
            &mut report,
        )
        .await
        {
            Ok(()) => break,
            Err(e) if matches!(until, Until::Shutdown(_)) => {
                tracing::error!("uplink: {e}; trying again in {} s", s.retry_s);
                tokio::select! {
                    () = tokio::time::sleep(Duration::from_secs_f64(s.retry_s)) => {}
                    () = until.reached() => break,
                }
            }
            Err(e) => return Err(e),
        }
    }
    report.waiting = journal.waiting_to_uplink()?;
    Ok(report)
}

/// Connects, sends, reconnects while the link comes and goes, until `until`.
async fn connections(
    s: &UplinkSettings,
    broker: &Broker,
    tls: Option<&TlsConfiguration>,
    client_id: &str,
    journal: &mut Journal,
    until: &mut Until,
    report: &mut UplinkReport,
) -> Result<(), UplinkError> {
    let mut down_since: Option<Instant> = None;
    'connection: loop {
        let mut options = MqttOptions::new(client_id, broker.host.as_str(), broker.port);
        if let Some(t) = tls {
            options.set_transport(Transport::tls_with_config(t.clone()));
        }
        // The daemon's session persists at the broker (its id is the train's); a one-off
        // sender's is clean. What was not acknowledged is sent again from the journal either
        // way: each connection starts afresh.
        options
            .set_keep_alive(Duration::from_secs(5))
            .set_clean_session(matches!(until, Until::Drained(..)));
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
                    None if matches!(until, Until::Drained(..)) => break 'connection,
                    None => {}
                }
            }
            if until.now() {
                break 'connection;
            }
            // Returns at least every keep-alive (a ping), so the journal is looked at again;
            // a shutdown drops the connection wherever it is (what is in flight goes again).
            let event = tokio::select! {
                e = events.poll() => e,
                () = until.reached() => break 'connection,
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
        tokio::select! {
            () = tokio::time::sleep(Duration::from_secs_f64(s.retry_s)) => {}
            () = until.reached() => break 'connection,
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn broker_urls_are_read_or_refused_naming_what_is_wrong() {
        let at = |host: &str, port, tls| Broker {
            host: host.into(),
            port,
            tls,
        };
        assert_eq!(
            broker_of("mqtt://office.example:8883").unwrap(),
            at("office.example", 8883, false)
        );
        assert_eq!(
            broker_of("mqtt://10.0.0.2").unwrap(),
            at("10.0.0.2", 1883, false)
        );
        assert_eq!(
            broker_of("mqtts://office.example").unwrap(),
            at("office.example", 8883, true)
        );
        for (url, needle) in [
            ("http://x:1", "expected mqtt://"),
            ("mqtts:/x:8883", "mqtts://HOST"),
            ("mqtt://x:0", "port"),
            ("mqtt://x:port", "port"),
            ("mqtt://", "no host"),
        ] {
            let e = broker_of(url).unwrap_err().to_string();
            assert!(e.contains(needle) && e.contains(url), "{url}: {e}");
        }
    }
}
