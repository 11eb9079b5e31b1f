//! The supervisor's iceoryx2 ports, and what they failed to send or receive.

use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use tsm_runtime::rt::now_ns;
use tsm_wire::ipc::{self, ControlResponse, ControllerCommand, PlantCmd, PlantCommand, TickRecord, RECORD_BUFFER};
use tsm_wire::stack::{port_error, Ipc, StackError, StackServices};

use super::join::DiagnosticsJoin;

/// Most records held in the diagnostics join at once (the rest wait in the record buffer).
pub const JOIN_BACKLOG: usize = 8192;

/// A `switch` request held until its switch shows in the records.
pub type PendingRequest = iceoryx2::active_request::ActiveRequest<Ipc, ipc::ControlRequest, (), ControlResponse, ()>;

/// The listener of the plant's "records waiting" event.
pub type RecordsListener = iceoryx2::port::listener::Listener<Ipc>;

/// The supervisor's ports, and what they failed to send or receive.
pub struct Ports<const N: usize> {
    pub(crate) record: iceoryx2::port::subscriber::Subscriber<Ipc, TickRecord<N>, ()>,
    /// "Records are waiting", notified by plant-proc every few thousand ticks and after its
    /// last record: what the watch loop's WaitSet waits on besides its interval.
    records_ready: Option<RecordsListener>,
    diagnostics: iceoryx2::port::subscriber::Subscriber<Ipc, ipc::Diagnostics<N>, ()>,
    pub(crate) lifecycle: iceoryx2::port::subscriber::Subscriber<Ipc, ipc::Lifecycle, ()>,
    plant_cmd: iceoryx2::port::publisher::Publisher<Ipc, PlantCommand, ()>,
    ctrl_cmd: iceoryx2::port::publisher::Publisher<Ipc, ControllerCommand, ()>,
    pub(crate) server: iceoryx2::port::server::Server<Ipc, ipc::ControlRequest, (), ControlResponse, ()>,
    /// Two hosts: this host's `link-wake` event, notified after each controller command so
    /// that the link carries it at once (not only with the plant's next state).
    link_wake: Option<LinkWakeNotifier>,
    pub(crate) send_failures: std::cell::Cell<u64>,
    pub(crate) receive_failures: std::cell::Cell<u64>,
}

/// The `link-wake` event's service (kept for the notifier's lifetime) and its notifier.
type LinkWakeNotifier =
    (iceoryx2::service::port_factory::event::PortFactory<Ipc>, iceoryx2::port::notifier::Notifier<Ipc>);

impl<const N: usize> Ports<N> {
    /// The supervisor's ports on the services it created.
    pub fn new(s: &StackServices<N>) -> Result<Self, StackError> {
        let n = &s.names;
        Ok(Self {
            record: s
                .record
                .subscriber_builder()
                .buffer_size(RECORD_BUFFER)
                .create()
                .map_err(port_error("subscriber", &n.record))?,
            records_ready: Some(
                s.records_event.listener_builder().create().map_err(port_error("listener", &n.record))?,
            ),
            diagnostics: s
                .diagnostics
                .subscriber_builder()
                .buffer_size(RECORD_BUFFER)
                .create()
                .map_err(port_error("subscriber", &n.diagnostics))?,
            lifecycle: s.lifecycle.subscriber_builder().create().map_err(port_error("subscriber", &n.lifecycle))?,
            plant_cmd: s
                .plant_cmd
                .publisher_builder()
                .backpressure_strategy(BackpressureStrategy::DiscardData)
                .create()
                .map_err(port_error("publisher", &n.plant_cmd))?,
            ctrl_cmd: s
                .controller_cmd
                .publisher_builder()
                .backpressure_strategy(BackpressureStrategy::DiscardData)
                .create()
                .map_err(port_error("publisher", &n.controller_cmd))?,
            server: s
                .control
                .as_ref()
                .expect("the supervisor creates the control service")
                .server_builder()
                .create()
                .map_err(port_error("server", &n.control))?,
            link_wake: None,
            send_failures: std::cell::Cell::new(0),
            receive_failures: std::cell::Cell::new(0),
        })
    }

    /// Two hosts: opens (or creates) this host's `link-wake` event of stack `stack`, to
    /// notify after each controller command.
    pub fn wake_link_after_commands(
        &mut self,
        node: &iceoryx2::node::Node<Ipc>,
        stack: &str,
    ) -> Result<(), StackError> {
        self.link_wake = Some(tsm_wire::stack::link_wake_event_notifier(node, stack)?);
        Ok(())
    }

    /// Counts a failed send.
    pub fn count<T, E>(&self, sent: Result<T, E>) {
        if sent.is_err() {
            self.send_failures.set(self.send_failures.get() + 1);
        }
    }

    /// Counts a failed receive.
    pub fn receive_failed(&self) {
        self.receive_failures.set(self.receive_failures.get() + 1);
    }

    /// Sends the plant a command of `kind`.
    pub fn plant(&self, kind: PlantCmd) {
        self.count(self.plant_cmd.send_copy(PlantCommand { kind, ..Default::default() }));
    }

    /// Sends the plant START with tick 0 due at `t0_ns`.
    pub fn start_plant(&self, t0_ns: u64) {
        self.count(self.plant_cmd.send_copy(PlantCommand { kind: PlantCmd::START, reserved: 0, t0_ns }));
    }

    /// Sends the controller a law switch to `law` at tick `at_tick` (or [`ipc::NEXT_TICK`]).
    pub fn switch_law(&self, law: tsm_core::LawId, at_tick: u64) {
        self.count(self.ctrl_cmd.send_copy(ControllerCommand {
            law: ipc::LawCode::of(law),
            reserved: 0,
            at_tick,
            id: 0,
        }));
        if let Some((_, n)) = &self.link_wake {
            self.count(n.notify());
        }
    }

    /// Whether records wait in the record service.
    pub fn records_waiting(&self) -> bool {
        self.record.has_samples().unwrap_or(false)
    }

    /// The records event's listener, for the watch loop's WaitSet (made with the ports, before
    /// any child starts, so that no notification is missed); `None` once taken.
    pub fn take_records_listener(&mut self) -> Option<RecordsListener> {
        self.records_ready.take()
    }

    /// Moves the records waiting in the record service into `join`, up to [`JOIN_BACKLOG`]
    /// held and at most `max` of them; true when it stopped at either bound (more may wait).
    pub fn drain_records(&self, join: &mut DiagnosticsJoin<N>, max: usize) -> bool {
        let now = now_ns();
        // Bounded: what the writer has not taken yet stays in iceoryx2's record buffer.
        for _ in 0..max {
            if join.backlog() >= JOIN_BACKLOG {
                return true;
            }
            match self.record.receive() {
                Ok(Some(sample)) => join.record(*sample, now),
                Ok(None) => return false,
                Err(_) => {
                    self.receive_failed();
                    return false;
                }
            }
        }
        true
    }

    /// Moves the diagnostics samples waiting into `join`, at most `max` of them, and none that
    /// is too far ahead of the records for the join to hold (those wait in the subscriber's
    /// buffer, as deep as the record buffer).
    pub fn drain_diagnostics(&self, join: &mut DiagnosticsJoin<N>, max: usize) {
        for _ in 0..max {
            if !join.has_room() {
                break;
            }
            match self.diagnostics.receive() {
                Ok(Some(sample)) => {
                    if !join.diagnostics(*sample) {
                        break;
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    self.receive_failed();
                    break;
                }
            }
        }
    }
}
