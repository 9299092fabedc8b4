//! Alarms and status over iceoryx2 shared memory: fixed-size `#[repr(C)]` payloads
//! (zero-copy; the layout is mirrored by `examples/subscriber.py`), an event service of the
//! same name that wakes subscribers (no polling), and a status service at 1 Hz.
//!
//! Every process opening a service must ask for the same settings ([`ServiceSettings`]): the
//! creator fixes them. Safe overflow is off, so a full subscriber never loses samples it
//! already holds (by default iceoryx2 silently overwrites the oldest); a sample that finds a
//! subscriber's buffer full is not delivered to it and counted (`undelivered`), so a slow or
//! crashed subscriber never blocks the pipeline. The journal, not the bus, is the record:
//! a subscriber that fell behind reads what it missed with `axlewatch alarms --since`.

use crate::alarm::Alarm;
use crate::wheel::VehicleAlarm;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::{EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};

mod payload;
pub use payload::{text, AlarmPayload, StatusPayload, VehiclePayload, ID_BYTES, MODEL_BYTES};

/// Settings every process must open the services with.
#[derive(Debug, Clone, PartialEq)]
pub struct ServiceSettings {
    /// Alarm service (publish-subscribe and event).
    pub alarm_service: String,
    /// Status service.
    pub status_service: String,
    /// Vehicle alarm service.
    pub vehicle_service: String,
    /// Samples a subscriber may hold unread.
    pub subscriber_buffer: usize,
    /// iceoryx2's directory of node and service files; empty: iceoryx2's own setting (its
    /// config file, else `/tmp/iceoryx2/`). Publisher and subscribers must use the same.
    pub root_path: String,
}

/// Most subscribers per service.
pub const MAX_SUBSCRIBERS: usize = 8;

/// Why the bus failed.
#[derive(Debug, thiserror::Error)]
#[error("iceoryx2 {what}: {message}")]
pub struct BusError {
    /// What was being done.
    pub what: String,
    /// iceoryx2's account.
    pub message: String,
}

fn bus_err(what: &str) -> impl Fn(&dyn std::fmt::Display) -> BusError + '_ {
    move |e| BusError {
        what: what.to_string(),
        message: e.to_string(),
    }
}

/// Opens a node for the daemon or a subscriber under `root_path` (see
/// [`ServiceSettings::root_path`]).
pub fn node(name: &str, root_path: &str) -> Result<Node<ipc::Service>, BusError> {
    node_cleaning_up(name, root_path).map(|(n, _)| n)
}

/// Opens a node, then removes the resources that dead nodes (a daemon or subscriber killed
/// without cleaning up) left behind; returns the node and how many dead nodes were removed.
pub fn node_cleaning_up(
    name: &str,
    root_path: &str,
) -> Result<(Node<ipc::Service>, u64), BusError> {
    // IOX2_LOG_LEVEL still raises the level.
    set_log_level_from_env_or(LogLevel::Error);
    let e = bus_err("node");
    let name: NodeName = name.try_into().map_err(|x| e(&format!("{x:?}")))?;
    // The library would clean up silently on creation; done here instead, so it is reported.
    let mut config = iceoryx2::config::Config::global_config().clone();
    config.global.node.cleanup_dead_nodes_on_creation = false;
    if !root_path.is_empty() {
        let path = iceoryx2::prelude::Path::new(root_path.as_bytes())
            .map_err(|x| e(&format!("root path {root_path:?}: {x:?}")))?;
        config.global.set_root_path(&path);
    }
    let node = NodeBuilder::new()
        .name(&name)
        .config(&config)
        .create::<ipc::Service>()
        .map_err(|x| e(&x))?;
    let mut cleaned = node.try_cleanup_dead_nodes();
    // Also when iceoryx2 reports no failure: without a node's details it cleans up under its
    // default root, not the configured one.
    let n = remove_orphaned_dead_nodes(node.config());
    cleaned.cleanups += n;
    cleaned.failed_cleanups = cleaned.failed_cleanups.saturating_sub(n);
    if cleaned.cleanups > 0 || cleaned.failed_cleanups > 0 {
        tracing::warn!(
            removed = cleaned.cleanups,
            failed = cleaned.failed_cleanups,
            "removed the stale iceoryx2 resources of dead nodes (a crashed daemon or subscriber)"
        );
    }
    Ok((node, cleaned.cleanups))
}

/// Removes the dead nodes that iceoryx2 0.10 cannot remove, returns how many: those whose
/// details are gone but which still tag services (and their ports) that are gone too (found
/// after many killed test daemons: a process killed during a clean-up). Without its details
/// iceoryx2 cleans up under its default root, the tags keep the node's directory from being
/// removed, and every later start reports the same failure. A node with its details or a tag
/// of an existing service is left to iceoryx2.
fn remove_orphaned_dead_nodes(config: &iceoryx2::config::Config) -> u64 {
    use std::os::unix::ffi::OsStrExt;
    let g = &config.global;
    let (nodes, services) = (
        iox2_dir(config, g.node.directory.as_bytes()),
        iox2_dir(config, g.service.directory.as_bytes()),
    );
    let prefix = g.prefix.as_bytes().to_vec();
    let tag_suffix = g.node.service_tag_suffix.as_bytes().to_vec();
    let record_suffix = g.service.static_config_storage_suffix.as_bytes().to_vec();
    let monitor_suffix = g.node.monitor_suffix.as_bytes().to_vec();
    let port_suffix = g.node.port_tag_suffix.as_bytes().to_vec();
    let mut dead = Vec::new();
    let _ = Node::<ipc::Service>::list(config, |state| {
        use iceoryx2::node::NodeView;
        if let NodeState::Dead(n) = &state {
            if n.details().is_none() {
                dead.push(n.id().value().to_string());
            }
        }
        CallbackProgression::Continue
    });
    let mut removed = 0;
    'node: for id in dead {
        let dir = nodes.join(&id);
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        let mut orphans = Vec::new();
        for e in entries.flatten() {
            let name = e.file_name();
            let Some(rest) = name.as_bytes().strip_prefix(prefix.as_slice()) else {
                continue 'node; // not iceoryx2's: not the case handled here
            };
            if let Some(hash) = rest.strip_suffix(tag_suffix.as_slice()) {
                if services
                    .join(iox2_file(config, &[hash, &record_suffix]))
                    .exists()
                {
                    continue 'node;
                }
            } else if !rest.ends_with(&port_suffix) {
                continue 'node;
            }
            orphans.push(e.path());
        }
        if orphans.iter().any(|p| std::fs::remove_file(p).is_err())
            || std::fs::remove_dir(&dir).is_err()
        {
            continue;
        }
        // Its monitor: `<prefix><id><monitor suffix>` and the files named after it.
        let monitor = iox2_file(config, &[id.as_bytes(), &monitor_suffix]);
        if let Ok(entries) = std::fs::read_dir(&nodes) {
            for e in entries.flatten() {
                if e.file_name().as_bytes().starts_with(monitor.as_bytes()) {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
        removed += 1;
    }
    removed
}

fn service_name(name: &str) -> Result<ServiceName, BusError> {
    name.try_into()
        .map_err(|x| bus_err(name)(&format!("not a service name: {x:?}")))
}

/// An open-or-create error that says the service hangs in creation.
trait HangsInCreation {
    fn hangs_in_creation(&self) -> bool;
}

impl HangsInCreation for PublishSubscribeOpenOrCreateError {
    fn hangs_in_creation(&self) -> bool {
        matches!(
            self,
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                PublishSubscribeOpenError::HangsInCreation
            ) | PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(
                PublishSubscribeCreateError::HangsInCreation
            )
        )
    }
}

impl HangsInCreation for EventOpenOrCreateError {
    fn hangs_in_creation(&self) -> bool {
        matches!(
            self,
            EventOpenOrCreateError::EventOpenError(EventOpenError::HangsInCreation)
        )
    }
}

/// Runs `open_or_create`; when the service hangs in creation, removes its remains and tries
/// once more.
///
/// A process killed while creating a service leaves one that no process can ever open or
/// create again and that no dead-node cleanup removes (no node was registered in it yet):
/// without this, a daemon killed at start-up would fail at every restart. iceoryx2 reports
/// it only after its creation timeout (1 s by default), far longer than a live creation takes.
fn open_or_repair<T, E: HangsInCreation>(
    node: &Node<ipc::Service>,
    name: &ServiceName,
    pattern: MessagingPattern,
    mut open_or_create: impl FnMut() -> Result<T, E>,
) -> Result<T, E> {
    match open_or_create() {
        Err(e) if e.hangs_in_creation() => {
            remove_half_created(node, name, pattern);
            open_or_create()
        }
        r => r,
    }
}

/// Removes what a creator killed while creating service `name` left.
fn remove_half_created(node: &Node<ipc::Service>, name: &ServiceName, pattern: MessagingPattern) {
    use std::os::unix::fs::PermissionsExt;
    let record = static_record(node.config(), name, pattern);
    // iceoryx2 writes the record, syncs it, then makes it read-only: still owner-writable, it
    // is one whose creator died before finishing it (the sync can take a while here).
    let unfinished = std::fs::metadata(&record).is_ok_and(|m| m.permissions().mode() & 0o222 != 0);
    let (how, result) = if unfinished {
        (
            "unfinished record",
            std::fs::remove_file(&record).map_err(|e| e.to_string()),
        )
    } else {
        // SAFETY: a service that hangs in creation cannot be opened, so no process uses it.
        let r = unsafe { node.force_remove_service(name, pattern) };
        (
            "record without a dynamic config",
            r.map(|_| ()).map_err(|e| format!("{e:?}")),
        )
    };
    match result {
        Ok(()) => tracing::warn!(
            service = %name, ?pattern, record = %record.display(), how,
            "removed a half-created iceoryx2 service (its creator was killed creating it)"
        ),
        Err(error) => tracing::warn!(
            service = %name, ?pattern, record = %record.display(), how, error,
            "a half-created iceoryx2 service could not be removed"
        ),
    }
}

/// Where iceoryx2 keeps the static record of service `name` (`<root>/services/iox2_<hash>.service`
/// with the default config).
fn static_record(
    config: &iceoryx2::config::Config,
    name: &ServiceName,
    pattern: MessagingPattern,
) -> std::path::PathBuf {
    use iceoryx2::service::service_hash::ServiceHash;
    let hash = ServiceHash::new::<<ipc::Service as iceoryx2::service::Service>::ServiceNameHasher>(
        name, pattern,
    );
    let g = &config.global;
    iox2_dir(config, g.service.directory.as_bytes()).join(iox2_file(
        config,
        &[
            hash.as_str().as_bytes(),
            g.service.static_config_storage_suffix.as_bytes(),
        ],
    ))
}

/// A directory under iceoryx2's root (`nodes`, `services`).
fn iox2_dir(config: &iceoryx2::config::Config, dir: &[u8]) -> std::path::PathBuf {
    use std::os::unix::ffi::OsStrExt;
    let os = |b: &[u8]| std::ffi::OsStr::from_bytes(b).to_owned();
    std::path::PathBuf::from(os(config.global.root_path().as_bytes())).join(os(dir))
}

/// An iceoryx2 file name: the prefix, then `parts`.
fn iox2_file(config: &iceoryx2::config::Config, parts: &[&[u8]]) -> std::ffi::OsString {
    use std::os::unix::ffi::OsStrExt;
    let name = [&[config.global.prefix.as_bytes()], parts]
        .concat()
        .concat();
    std::ffi::OsStr::from_bytes(&name).to_owned()
}

/// A publish-subscribe service's port factory.
pub type PubSub<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;

/// Opens (or creates) the publish-subscribe service `service` of `T`. Every process opening
/// it asks for the same buffer, history and overflow (the creator fixes them).
fn open_pubsub<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    service: &str,
    buffer: usize,
    history: usize,
    safe_overflow: bool,
) -> Result<PubSub<T>, BusError> {
    let e = bus_err(service);
    let name = service_name(service)?;
    open_or_repair(node, &name, MessagingPattern::PublishSubscribe, || {
        node.service_builder(&name)
            .publish_subscribe::<T>()
            .enable_safe_overflow(safe_overflow)
            .subscriber_max_buffer_size(buffer)
            .history_size(history)
            .max_publishers(4)
            .max_subscribers(MAX_SUBSCRIBERS)
            .open_or_create()
    })
    .map_err(|x| {
        let mut err = e(&x);
        if matches!(
            x,
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                PublishSubscribeOpenError::IncompatibleTypes
            )
        ) {
            err.message = format!(
                "{}: another process has it open with a payload other than this one's \
                 {}-byte {} (an older axlewatch or subscriber still running?)",
                err.message,
                std::mem::size_of::<T>(),
                std::any::type_name::<T>()
                    .rsplit("::")
                    .next()
                    .unwrap_or("payload")
            );
        }
        err
    })
}

/// Opens (or creates) the alarm publish-subscribe service with the shared settings.
pub fn alarm_service(
    node: &Node<ipc::Service>,
    s: &ServiceSettings,
) -> Result<PubSub<AlarmPayload>, BusError> {
    open_pubsub(node, &s.alarm_service, s.subscriber_buffer, 0, false)
}

/// Opens (or creates) the alarm event service.
pub fn alarm_event(
    node: &Node<ipc::Service>,
    s: &ServiceSettings,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, BusError> {
    let e = bus_err(&s.alarm_service);
    let name = service_name(&s.alarm_service)?;
    open_or_repair(node, &name, MessagingPattern::Event, || {
        node.service_builder(&name).event().open_or_create()
    })
    .map_err(|x| e(&x))
}

/// Opens (or creates) the status service (subscribers keep the newest sample; safe overflow,
/// iceoryx2's default: a full subscriber loses its oldest status, not the newest).
pub fn status_service(
    node: &Node<ipc::Service>,
    s: &ServiceSettings,
) -> Result<PubSub<StatusPayload>, BusError> {
    open_pubsub(node, &s.status_service, 4, 1, true)
}

/// Opens (or creates) the vehicle alarm service (defective wheels). As for track alarms, the
/// journal is the record: a subscriber that connects late reads them with `axlewatch alarms
/// --target vehicle`.
pub fn vehicle_service(
    node: &Node<ipc::Service>,
    s: &ServiceSettings,
) -> Result<PubSub<VehiclePayload>, BusError> {
    open_pubsub(node, &s.vehicle_service, s.subscriber_buffer, 0, false)
}

/// The daemon's publishers.
pub struct AlarmBus {
    _node: Node<ipc::Service>,
    service: PubSub<AlarmPayload>,
    alarms: iceoryx2::port::publisher::Publisher<ipc::Service, AlarmPayload, ()>,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    status: iceoryx2::port::publisher::Publisher<ipc::Service, StatusPayload, ()>,
    vehicle: iceoryx2::port::publisher::Publisher<ipc::Service, VehiclePayload, ()>,
}

impl AlarmBus {
    /// Opens the services and their publishers.
    pub fn open(s: &ServiceSettings) -> Result<AlarmBus, BusError> {
        // Named after the service: which daemon a node was is visible in `iox2 node list`.
        let (node, _) = node_cleaning_up(&format!("axlewatch-{}", s.alarm_service), &s.root_path)?;
        let service = alarm_service(&node, s)?;
        let alarms = service
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|x| bus_err("alarm publisher")(&x))?;
        let notifier = alarm_event(&node, s)?
            .notifier_builder()
            .create()
            .map_err(|x| bus_err("alarm notifier")(&x))?;
        let status = status_service(&node, s)?
            .publisher_builder()
            .create()
            .map_err(|x| bus_err("status publisher")(&x))?;
        let vehicle = vehicle_service(&node, s)?
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|x| bus_err("vehicle alarm publisher")(&x))?;
        Ok(AlarmBus {
            _node: node,
            service,
            alarms,
            notifier,
            status,
            vehicle,
        })
    }

    /// Publishes one alarm and wakes the subscribers; returns (subscribers that received it,
    /// subscribers connected).
    pub fn publish(&self, a: &Alarm) -> Result<(usize, usize), BusError> {
        let e = bus_err("alarm publish");
        let connected = self.alarm_subscribers();
        let sample = self.alarms.loan_uninit().map_err(|x| e(&x))?;
        let n = sample
            .write_payload(AlarmPayload::from(a))
            .send()
            .map_err(|x| e(&x))?;
        self.notifier.notify().map_err(|x| e(&x))?;
        Ok((n, connected))
    }

    fn alarm_subscribers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Publishes one vehicle alarm; returns the subscribers that received it.
    pub fn publish_vehicle(&self, v: &VehicleAlarm) -> Result<usize, BusError> {
        let e = bus_err("vehicle alarm publish");
        let sample = self.vehicle.loan_uninit().map_err(|x| e(&x))?;
        sample
            .write_payload(VehiclePayload::from(v))
            .send()
            .map_err(|x| e(&x))
    }

    /// Publishes a status sample.
    pub fn status(&self, s: StatusPayload) -> Result<(), BusError> {
        let e = bus_err("status publish");
        let sample = self.status.loan_uninit().map_err(|x| e(&x))?;
        sample.write_payload(s).send().map_err(|x| e(&x))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests;
