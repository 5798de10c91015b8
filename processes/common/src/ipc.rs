//! iceoryx2 for the process group: one node per process, the group's
//! services with fixed QoS, producers that publish and notify, consumers
//! that sleep until notified.
//!
//! Every data stream is a publish-subscribe service plus an event service
//! of the same name (docs/iceoryx2-notes.md §1.8, §6). Producers send, then
//! notify [`event_id::DATA`]; consumers attach their listener to a WaitSet
//! and drain their subscriber when woken. The event service also reports
//! producers created, dropped and dead, so a consumer can tell a restart from
//! a gap.
//!
//! QoS are fixed per service in [`Qos::for_service`]: whoever creates a
//! service creates it with these, and every opener asks for the same, so the
//! open order of the processes does not matter. Safe overflow is on
//! everywhere (a slow consumer loses its oldest samples and sees the gap in
//! the sequence numbers) and never combined with `RetryUntilDelivered`: a slow
//! mapper must never stall the scanner (§1.7).

use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::{PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError};
use tilt3d_config::IpcConfig;
use tilt3d_shared_types::services::{self, event_id};

/// The service flavour of the group: inter-process, single-threaded ports.
pub type Svc = ipc::Service;

/// A request-response service of the group (no user headers).
pub type RequestResponse<Req, Rep> =
    iceoryx2::service::port_factory::request_response::PortFactory<Svc, Req, (), Rep, ()>;

/// Why IPC setup or a transfer failed. Messages name the service.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    #[error("invalid iceoryx2 setting {what}: {value:?}")]
    Setting { what: &'static str, value: String },
    #[error("cannot create iceoryx2 node {role:?}: {detail}")]
    Node { role: String, detail: String },
    #[error(
        "service {service:?} carries a different wire format than this build ({type_name}); \
         the processes were built from different commits (wire version {version}): rebuild and restart the group"
    )]
    WireMismatch { service: String, type_name: &'static str, version: u32 },
    #[error("service {service:?}: {detail}")]
    Service { service: String, detail: String },
    #[error("service {service:?}: {op} failed: {detail}")]
    Port { service: String, op: &'static str, detail: String },
}

fn port_err(service: &str, op: &'static str, e: impl Debug) -> IpcError {
    IpcError::Port { service: service.to_string(), op, detail: format!("{e:?}") }
}

/// Quality of service of one pub/sub stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Samples a late or restarted subscriber receives on connecting.
    pub history: usize,
    /// Queue depth of each subscriber.
    pub buffer: usize,
    pub max_publishers: usize,
    pub max_subscribers: usize,
    pub max_nodes: usize,
    /// Samples a publisher may hold loaned at once.
    pub max_loans: usize,
}

impl Qos {
    /// The QoS of each service of the group. Port limits have headroom (two
    /// per expected port) so a restarted process finds a slot even before
    /// its dead predecessor is cleaned up (docs/iceoryx2-notes.md §1.13, §6).
    pub fn for_service(service: &str, ipc: &IpcConfig) -> Self {
        let base = Qos { history: 1, buffer: 4, max_publishers: 2, max_subscribers: 8, max_nodes: 24, max_loans: 2 };
        match service {
            // ≥ 1 s of scans stay queued for a restarted mapper (issue 6).
            services::SCAN => Qos { history: ipc.scan_history, buffer: ipc.scan_history, ..base },
            // The mapper drains these once per scan (40 ms: 8 turntable and 4
            // pose samples). History and queues cover the scan history window
            // (≥ 1 s) so that a restarted mapper can still place every scan it
            // missed: per 40 ms scan, 8 states at 200 Hz and 4 poses at 100 Hz.
            services::TURNTABLE_STATE => Qos { history: 8 * ipc.scan_history, buffer: 8 * ipc.scan_history, ..base },
            services::POSE => Qos { history: 4 * ipc.scan_history, buffer: 4 * ipc.scan_history, ..base },
            services::MAP_TILE => Qos { history: 1, buffer: 2, ..base },
            // Navigation and the tools read every verdict: 2.5 s of them queue up.
            services::FLATNESS => Qos { history: 1, buffer: 64, ..base },
            services::HEARTBEAT => Qos { history: 8, buffer: 32, max_publishers: 24, max_subscribers: 8, ..base },
            _ => base,
        }
    }
}

/// The iceoryx2 configuration of the group: its own root path and prefix so
/// that separate groups (and parallel tests) never see each other.
pub fn iceoryx_config(cfg: &IpcConfig) -> Result<Config, IpcError> {
    let mut c = Config::default();
    let mut root = cfg.root_path.display().to_string();
    if !root.ends_with('/') {
        root.push('/');
    }
    let path = iceoryx2::prelude::Path::new(root.as_bytes())
        .map_err(|_| IpcError::Setting { what: "ipc.root_path", value: root.clone() })?;
    c.global.set_root_path(&path);
    c.global.prefix = FileName::new(cfg.prefix.as_bytes())
        .map_err(|_| IpcError::Setting { what: "ipc.prefix", value: cfg.prefix.clone() })?;
    Ok(c)
}

/// One process's iceoryx2 node.
pub struct Ipc {
    node: Node<Svc>,
    config: Config,
    ipc: IpcConfig,
    role: String,
}

impl Ipc {
    /// Creates the node `role` in the group `cfg`. Node creation also cleans
    /// up nodes of dead processes (iceoryx2's default), which is what lets a
    /// killed process be restarted in place.
    pub fn new(role: &str, cfg: &IpcConfig) -> Result<Self, IpcError> {
        let config = iceoryx_config(cfg)?;
        let name: NodeName = role
            .try_into()
            .map_err(|e| IpcError::Node { role: role.to_string(), detail: format!("bad node name: {e:?}") })?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<Svc>()
            .map_err(|e| IpcError::Node { role: role.to_string(), detail: format!("{e:?}") })?;
        tracing::info!(role, root = %cfg.root_path.display(), prefix = %cfg.prefix, "iceoryx2 node up");
        Ok(Self { node, config, ipc: cfg.clone(), role: role.to_string() })
    }

    pub fn node(&self) -> &Node<Svc> {
        &self.node
    }

    pub fn config(&self) -> &Config {
        &self.config
    }

    pub fn ipc_config(&self) -> &IpcConfig {
        &self.ipc
    }

    pub fn role(&self) -> &str {
        &self.role
    }

    /// True once SIGINT or SIGTERM arrived (for loops that do not sleep in a WaitSet).
    pub fn shutdown_requested(&self) -> bool {
        self.node.wait(Duration::ZERO).is_err()
    }

    /// A new WaitSet honouring SIGINT/SIGTERM.
    pub fn waitset(&self) -> Result<WaitSet<Svc>, IpcError> {
        WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<Svc>()
            .map_err(|e| IpcError::Service { service: "waitset".into(), detail: format!("{e:?}") })
    }

    fn event_service(
        &self,
        service: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<Svc>, IpcError> {
        let name: ServiceName =
            service.try_into().map_err(|e| IpcError::Service { service: service.into(), detail: format!("{e:?}") })?;
        self.node
            .service_builder(&name)
            .event()
            .max_notifiers(32)
            .max_listeners(32)
            .max_nodes(32)
            .notifier_created_event(EventId::new(event_id::PRODUCER_CREATED))
            .notifier_dropped_event(EventId::new(event_id::PRODUCER_DROPPED))
            .notifier_dead_event(EventId::new(event_id::PRODUCER_DEAD))
            .open_or_create()
            .map_err(|e| IpcError::Service { service: service.into(), detail: format!("event service: {e:?}") })
    }

    fn pubsub_service<T: Debug + ZeroCopySend + 'static>(
        &self,
        service: &str,
    ) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, T, ()>, IpcError> {
        let name: ServiceName =
            service.try_into().map_err(|e| IpcError::Service { service: service.into(), detail: format!("{e:?}") })?;
        let q = Qos::for_service(service, &self.ipc);
        self.node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .history_size(q.history)
            .subscriber_max_buffer_size(q.buffer)
            .subscriber_max_borrowed_samples(2)
            .max_publishers(q.max_publishers)
            .max_subscribers(q.max_subscribers)
            .max_nodes(q.max_nodes)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| match e {
                PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::IncompatibleTypes,
                ) => {
                    IpcError::WireMismatch {
                        service: service.into(),
                        // SAFETY: type_name() only returns the literal the derive generated.
                        type_name: unsafe { <T as ZeroCopySend>::type_name() },
                        version: tilt3d_shared_types::WIRE_VERSION,
                    }
                }
                other => IpcError::Service { service: service.into(), detail: format!("{other:?}") },
            })
    }

    /// The request-response service `service` (the turntable's commands),
    /// opened or created with iceoryx2's defaults by server and clients alike.
    pub fn request_response<Req, Rep>(&self, service: &str) -> Result<RequestResponse<Req, Rep>, IpcError>
    where
        Req: Debug + ZeroCopySend + Copy + 'static,
        Rep: Debug + ZeroCopySend + Copy + 'static,
    {
        let name: ServiceName =
            service.try_into().map_err(|e| IpcError::Service { service: service.into(), detail: format!("{e:?}") })?;
        self.node
            .service_builder(&name)
            .request_response::<Req, Rep>()
            .open_or_create()
            .map_err(|e| IpcError::Service { service: service.into(), detail: format!("request-response: {e:?}") })
    }

    /// A producer of `T` on `service`: publisher + notifier.
    pub fn producer<T: Debug + ZeroCopySend + Copy + 'static>(&self, service: &str) -> Result<Producer<T>, IpcError> {
        let ps = self.pubsub_service::<T>(service)?;
        let q = Qos::for_service(service, &self.ipc);
        let publisher = ps
            .publisher_builder()
            .max_loaned_samples(q.max_loans)
            .create()
            .map_err(|e| port_err(service, "publisher", e))?;
        let notifier = self
            .event_service(service)?
            .notifier_builder()
            .default_event_id(EventId::new(event_id::DATA))
            .create()
            .map_err(|e| port_err(service, "notifier", e))?;
        Ok(Producer { publisher, notifier, service: service.to_string(), sent: 0 })
    }

    /// A consumer of `T` on `service`: subscriber (asking for the service's
    /// whole history) + listener.
    pub fn consumer<T: Debug + ZeroCopySend + Copy + 'static>(&self, service: &str) -> Result<Consumer<T>, IpcError> {
        let ps = self.pubsub_service::<T>(service)?;
        let q = Qos::for_service(service, &self.ipc);
        let subscriber = ps
            .subscriber_builder()
            .buffer_size(q.buffer)
            .history_request(q.history)
            .create()
            .map_err(|e| port_err(service, "subscriber", e))?;
        let listener =
            self.event_service(service)?.listener_builder().create().map_err(|e| port_err(service, "listener", e))?;
        Ok(Consumer { subscriber, listener, service: service.to_string() })
    }

    /// Removes the resources of dead nodes of the group and says which ones
    /// died. Called when a producer missed its deadline; iceoryx2 then emits
    /// the dead producer's `PRODUCER_DEAD` event to its listeners.
    pub fn cleanup_dead_nodes(&self) -> usize {
        let mut dead = Vec::new();
        let _ = Node::<Svc>::list(&self.config, |state| {
            if let NodeState::Dead(view) = state {
                let who =
                    view.details().as_ref().map(|d| d.name().to_string()).unwrap_or_else(|| "unnamed".to_string());
                match view.try_remove_stale_resources() {
                    Ok(_) => dead.push(who),
                    Err(e) => {
                        tracing::debug!(node = %who, error = ?e, "dead node not cleaned (another process may be on it)")
                    }
                }
            }
            CallbackProgression::Continue
        });
        for who in &dead {
            tracing::warn!(node = %who, "cleaned up the resources of a dead process");
        }
        dead.len()
    }

    /// Names of the living nodes of the group (for status tools).
    pub fn alive_nodes(&self) -> Vec<(String, u32)> {
        let mut out = Vec::new();
        let _ = Node::<Svc>::list(&self.config, |state| {
            if let NodeState::Alive(view) = state
                && let Some(d) = view.details()
            {
                out.push((d.name().to_string(), view.id().pid::<Svc>().map(|p| p.value() as u32).unwrap_or(0)));
            }
            CallbackProgression::Continue
        });
        out
    }
}

/// Publishes `T` and wakes the consumers.
pub struct Producer<T: Debug + ZeroCopySend + Copy + 'static> {
    publisher: Publisher<Svc, T, ()>,
    notifier: Notifier<Svc>,
    service: String,
    sent: u64,
}

impl<T: Debug + ZeroCopySend + Copy + bytemuck::Zeroable + 'static> Producer<T> {
    /// Loans a sample, lets `fill` write it in place in shared memory (no
    /// copy on our side of the hop), sends it and notifies. Returns the
    /// number of subscribers it reached.
    pub fn publish_with(&mut self, fill: impl FnOnce(&mut T)) -> Result<usize, IpcError> {
        let sample = self.publisher.loan_uninit().map_err(|e| port_err(&self.service, "loan", e))?;
        let mut sample = sample.write_payload(T::zeroed());
        fill(sample.payload_mut());
        let reached = sample.send().map_err(|e| port_err(&self.service, "send", e))?;
        self.notify();
        self.sent += 1;
        Ok(reached)
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Producer<T> {
    /// Sends a copy of `value` and notifies.
    pub fn publish(&mut self, value: &T) -> Result<usize, IpcError> {
        let sample = self.publisher.loan_uninit().map_err(|e| port_err(&self.service, "loan", e))?;
        let sample = sample.write_payload(*value);
        let reached = sample.send().map_err(|e| port_err(&self.service, "send", e))?;
        self.notify();
        self.sent += 1;
        Ok(reached)
    }

    fn notify(&self) {
        // A failed wake-up is not a lost sample: the data is queued and the
        // consumer's deadline wakes it anyway.
        if let Err(e) = self.notifier.notify() {
            tracing::debug!(service = %self.service, error = ?e, "notify failed");
        }
    }

    /// Delivers history to late subscribers without sending (§1.6).
    pub fn update_connections(&self) {
        let _ = self.publisher.update_connections();
    }

    pub fn sent(&self) -> u64 {
        self.sent
    }

    pub fn service(&self) -> &str {
        &self.service
    }
}

/// What a consumer learned from the event side of its service.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Wakeup {
    /// Data notifications (may be fewer than samples: they coalesce).
    pub data: u64,
    /// A producer appeared (e.g. restarted).
    pub producer_created: bool,
    /// A producer left cleanly.
    pub producer_dropped: bool,
    /// A producer's process died and was cleaned up.
    pub producer_dead: bool,
}

/// Receives `T` and the wake-ups of its producers.
pub struct Consumer<T: Debug + ZeroCopySend + Copy + 'static> {
    subscriber: Subscriber<Svc, T, ()>,
    listener: Listener<Svc>,
    service: String,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Consumer<T> {
    /// The listener to attach to a WaitSet.
    pub fn listener(&self) -> &Listener<Svc> {
        &self.listener
    }

    pub fn service(&self) -> &str {
        &self.service
    }

    /// Consumes the pending event notifications without blocking.
    pub fn take_events(&self) -> Wakeup {
        let mut w = Wakeup::default();
        let _ = self.listener.try_wait(|e| match e.id.as_value() {
            event_id::DATA => w.data += e.count,
            event_id::PRODUCER_CREATED => w.producer_created = true,
            event_id::PRODUCER_DROPPED => w.producer_dropped = true,
            event_id::PRODUCER_DEAD => w.producer_dead = true,
            _ => {}
        });
        w
    }

    /// Calls `f` for every queued sample, oldest first; returns how many.
    pub fn drain(&self, mut f: impl FnMut(&T)) -> Result<usize, IpcError> {
        let mut n = 0;
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    f(&sample);
                    n += 1;
                }
                Ok(None) => return Ok(n),
                Err(e) => return Err(port_err(&self.service, "receive", e)),
            }
        }
    }

    /// The next queued sample, copied out.
    pub fn next(&self) -> Result<Option<T>, IpcError> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => Ok(Some(*sample)),
            Ok(None) => Ok(None),
            Err(e) => Err(port_err(&self.service, "receive", e)),
        }
    }

    /// Whether samples are waiting.
    pub fn has_samples(&self) -> bool {
        self.subscriber.has_samples().unwrap_or(false)
    }
}
