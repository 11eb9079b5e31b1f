//! The child set of a stack: `plant-proc` and `controller-proc` (or hand-started processes in
//! their place), their processes, spawning, killing, reaping, and which of them died.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::Child;
use std::time::{Duration, Instant};

use tsm_core::Exit;
use tsm_wire::ipc::Health;
use tsm_wire::stack::ControllerPeer;

use super::{child_binary, sched};

/// Why a child process could not be started.
#[derive(Debug, thiserror::Error)]
pub enum ChildError {
    /// The supervisor's own executable cannot be located (the children are looked for beside
    /// it).
    #[error("cannot locate the supervisor executable: {0}")]
    OwnExecutable(std::io::Error),
    /// The child's binary is not where it is looked for.
    #[error("cannot find `{name}` in {} (build the workspace: {build}, or set TSM_RT_BIN_DIR)", dir.display())]
    NotFound {
        /// The binary's name.
        name: String,
        /// Where it was looked for.
        dir: PathBuf,
        /// The build command that makes it.
        build: &'static str,
    },
    /// The OS refused to start it.
    #[error("cannot start {}: {source}", path.display())]
    Spawn {
        /// The binary.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
}

impl ChildError {
    /// The exit code: a binary that is not there is the installation's set-up (build it or
    /// point `TSM_RT_BIN_DIR` at it), bad input (2); a binary the OS does not start, or a
    /// supervisor that cannot find itself, is a failure of the machine (1).
    pub fn exit(&self) -> Exit {
        match self {
            ChildError::NotFound { .. } => Exit::Usage,
            ChildError::OwnExecutable(_) | ChildError::Spawn { .. } => Exit::Fault,
        }
    }
}

/// One child process and what the supervisor knows of it.
#[derive(Debug)]
pub struct ChildProc {
    /// `plant` or `controller`.
    pub role: &'static str,
    child: Option<Child>,
    /// Its health as the supervisor sees it.
    pub health: Health,
    /// It said it is ready (lifecycle READY, or a foreign controller's ports).
    pub ready: bool,
    /// What it reported on failing.
    pub detail: String,
    /// Its exit status, once reaped.
    pub exit: Option<String>,
    /// Its exit code, once reaped, if it exited (not killed by a signal).
    pub exit_code: Option<i32>,
    /// Started by hand (or on another host): the supervisor waits for it and never spawns it.
    pub by_hand: bool,
}

impl ChildProc {
    fn spawned(role: &'static str, child: Child) -> Self {
        Self {
            role,
            child: Some(child),
            health: Health::STARTING,
            ready: false,
            detail: String::new(),
            exit: None,
            exit_code: None,
            by_hand: false,
        }
    }

    fn external(role: &'static str) -> Self {
        Self {
            role,
            child: None,
            health: Health::STARTING,
            ready: false,
            detail: "external".into(),
            exit: None,
            exit_code: None,
            by_hand: true,
        }
    }

    /// Reaps the process if it ended.
    fn poll(&mut self) {
        if let Some(c) = &mut self.child {
            if let Ok(Some(status)) = c.try_wait() {
                self.exit = Some(status.to_string());
                self.exit_code = status.code();
                self.health = if status.success() { Health::EXITED } else { Health::DEAD };
                self.child = None;
            }
        }
    }

    /// Starting or alive.
    pub fn alive(&self) -> bool {
        self.health == Health::ALIVE || self.health == Health::STARTING
    }

    /// Its process id, while it runs (none for a hand-started process).
    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }

    fn kill(&mut self) {
        if let Some(ch) = &mut self.child {
            let _ = ch.kill();
            let _ = ch.wait();
        }
        self.child = None;
    }
}

/// Which child.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Which {
    /// plant-proc.
    Plant,
    /// controller-proc.
    Controller,
}

/// The plant and the controller of one stack (and, with the controller on another host, this
/// host's link-proc).
pub struct ChildSet {
    /// The plant.
    pub plant: ChildProc,
    /// The controller (on another host: known from its lifecycle and heartbeat only).
    pub controller: ChildProc,
    /// The controller was started by hand (or is foreign): its liveness is read from its ports.
    pub external_controller: bool,
    /// The controller is on another host (`--remote-controller`); its liveness is read from its
    /// heartbeat ([`super::remote::RemoteWatch`]), not from ports (they are the link's here).
    pub remote_controller: bool,
    /// This host's link-proc (two hosts, unless the link runs inside plant-proc).
    pub link: Option<ChildProc>,
    name: String,
    scenario: PathBuf,
    /// Starts the children (and restarts) at the supervisor's original priority.
    spawner: sched::Spawner,
}

impl ChildSet {
    /// Starts the children of stack `name` on the resolved `scenario`, except the roles in
    /// `external` (`plant`, `controller`), which are waited for.
    pub fn start(
        name: &str,
        scenario: &Path,
        external: &[String],
        remote: Option<&super::remote::LinkArgs>,
    ) -> Result<Self, ChildError> {
        let spawner = sched::Spawner::start();
        let is_external = |role: &str| external.iter().any(|e| e == role);
        // The link first (the plant notifies its wake event); none with the link inside
        // plant-proc (`--link-inprocess`), which gets the link's flags instead.
        let mut link = match remote {
            Some(l) if !l.link_inprocess => {
                Some(ChildProc::spawned("link-proc", spawn_link(&spawner, &l.link_proc_args(name))?))
            }
            _ => None,
        };
        let plant_extra: Vec<String> = remote.map(super::remote::LinkArgs::plant_args).unwrap_or_default();
        let plant = if is_external("plant") {
            ChildProc::external("plant")
        } else {
            match spawn(&spawner, "plant-proc", name, scenario, &plant_extra) {
                Ok(c) => ChildProc::spawned("plant", c),
                Err(e) => {
                    if let Some(l) = &mut link {
                        l.kill();
                    }
                    return Err(e);
                }
            }
        };
        let controller = if remote.is_some() {
            let mut c = ChildProc::external("controller");
            c.detail = "remote".into();
            c
        } else if is_external("controller") {
            ChildProc::external("controller")
        } else {
            match spawn(&spawner, "controller-proc", name, scenario, &[]) {
                Ok(c) => ChildProc::spawned("controller", c),
                Err(e) => {
                    let mut plant = plant;
                    plant.kill();
                    return Err(e);
                }
            }
        };
        Ok(Self {
            plant,
            controller,
            external_controller: is_external("controller") || remote.is_some(),
            remote_controller: remote.is_some(),
            link,
            name: name.to_string(),
            scenario: scenario.to_path_buf(),
            spawner,
        })
    }

    /// The child of `which`.
    pub fn get_mut(&mut self, which: Which) -> &mut ChildProc {
        match which {
            Which::Plant => &mut self.plant,
            Which::Controller => &mut self.controller,
        }
    }

    /// Reaps the children that ended.
    pub fn poll(&mut self) {
        self.plant.poll();
        self.controller.poll();
        if let Some(l) = &mut self.link {
            l.poll();
        }
    }

    /// This host's link-proc ended (two hosts only): its exit status.
    pub fn link_ended(&self) -> Option<String> {
        let l = self.link.as_ref()?;
        (!l.alive()).then(|| l.exit.clone().unwrap_or_else(|| "vanished".into()))
    }

    /// Both said they are ready.
    pub fn all_ready(&self) -> bool {
        self.plant.ready && self.controller.ready
    }

    /// The roles not ready yet.
    pub fn waiting(&self) -> Vec<&'static str> {
        [&self.plant, &self.controller].into_iter().filter(|c| !c.ready).map(|c| c.role).collect()
    }

    /// Whether every child not ready yet is one started by hand (or on another host).
    pub fn waiting_by_hand(&self) -> bool {
        [&self.plant, &self.controller].into_iter().filter(|c| !c.ready).all(|c| c.by_hand)
    }

    /// The first child that is neither starting nor alive.
    pub fn ended(&self) -> Option<&ChildProc> {
        [&self.plant, &self.controller].into_iter().chain(self.link.as_ref()).find(|c| !c.alive())
    }

    /// Whether a process the set started still runs.
    pub fn any_running(&self) -> bool {
        self.plant.child.is_some() || self.controller.child.is_some()
    }

    /// Kills (SIGKILL) and reaps both.
    pub fn kill_all(&mut self) {
        self.plant.kill();
        self.controller.kill();
        if let Some(l) = &mut self.link {
            l.kill();
        }
    }

    /// A hand-started controller: ready once it subscribes to the state and publishes torques
    /// (iceoryx2's port counts, no message of tsm-rt's own: a foreign controller sends none).
    pub fn note_external_controller_ready(&mut self, peer: ControllerPeer) {
        if self.external_controller && !self.controller.ready && peer.ready() {
            self.controller.ready = true;
            self.controller.health = Health::ALIVE;
        }
    }

    /// A hand-started controller is dead when its torque publisher is gone or the node that
    /// holds it is dead (iceoryx2's dynamic configuration and node list).
    pub fn check_external_controller(&mut self, peer: ControllerPeer) {
        if self.external_controller
            && self.controller.health == Health::ALIVE
            && (peer.dead || peer.torque_publishers == 0)
        {
            self.controller.health = Health::DEAD;
            self.controller.exit = Some(if peer.dead {
                "the iceoryx2 node holding its torque publisher is dead".into()
            } else {
                "its torque publisher is gone".into()
            });
        }
    }

    /// The controller died while the plant runs (`ending`: the run is ending anyway, so a
    /// controller that exited normally did not die).
    pub fn controller_died(&self, ending: bool) -> bool {
        // A remote controller's loss is seen by its heartbeat (`RemoteLost`), not here.
        !self.remote_controller
            && self.plant.alive()
            && (self.controller.health == Health::DEAD || (self.controller.health == Health::EXITED && !ending))
    }

    /// The plant is gone (reaped, or exited).
    pub fn plant_gone(&self) -> bool {
        !self.plant.alive() || self.plant.health == Health::EXITED
    }

    /// Asks the controller to stop (SIGTERM): the plant is gone.
    pub fn terminate_controller(&self) {
        if let Some(pid) = self.controller.pid() {
            // SAFETY: kill(2) with SIGTERM on our own child.
            unsafe { libc::kill(pid as i32, libc::SIGTERM) };
        }
    }

    /// Starts a new controller-proc with the extra arguments `extra` in place of the dead one.
    pub fn restart_controller(&mut self, extra: &[String]) -> Result<(), ChildError> {
        let c = spawn(&self.spawner, "controller-proc", &self.name, &self.scenario, extra)?;
        self.controller = ChildProc::spawned("controller", c);
        Ok(())
    }

    /// Waits up to `grace` for both to exit (calling `between` every 2 ms), then kills what is
    /// left, with a warning.
    pub fn leave(&mut self, grace: Duration, mut between: impl FnMut(&mut Self)) {
        let deadline = Instant::now() + grace;
        while self.any_running() && Instant::now() < deadline {
            between(self);
            self.poll();
            std::thread::sleep(Duration::from_millis(2));
        }
        // The link last: it carries the remote controller's last messages, then leaves on
        // SIGTERM.
        if let Some(pid) = self.link.as_ref().and_then(ChildProc::pid) {
            let until = Instant::now() + Duration::from_millis(300);
            while Instant::now() < until {
                between(self);
                std::thread::sleep(Duration::from_millis(5));
            }
            // SAFETY: kill(2) with SIGTERM on our own child.
            unsafe { libc::kill(pid as i32, libc::SIGTERM) };
            let until = Instant::now() + Duration::from_secs(2);
            while self.link.as_ref().is_some_and(|l| l.child.is_some()) && Instant::now() < until {
                self.poll();
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        between(self);
        for c in [&mut self.plant, &mut self.controller].into_iter().chain(self.link.as_mut()) {
            if c.child.is_some() {
                tracing::warn!("{} did not exit; killing it", c.role);
                c.kill();
            }
        }
    }
}

/// Starts this host's link-proc (from the spawner thread, as the children).
fn spawn_link(spawner: &sched::Spawner, args: &[String]) -> Result<Child, ChildError> {
    let path = child_binary("link-proc")?;
    let args = args.to_vec();
    spawner.run(move || {
        std::process::Command::new(&path)
            .args(args)
            .process_group(0)
            .spawn()
            .map_err(|source| ChildError::Spawn { path, source })
    })
}

/// Starts a child from the spawner thread, so that it does not inherit the watch loop's low
/// priority (see [`sched`]).
fn spawn(
    spawner: &sched::Spawner,
    binary: &str,
    name: &str,
    scenario: &Path,
    extra: &[String],
) -> Result<Child, ChildError> {
    let path = child_binary(binary)?;
    let (name, scenario, extra) = (name.to_string(), scenario.to_path_buf(), extra.to_vec());
    spawner.run(move || {
        std::process::Command::new(&path)
            .arg("--name")
            .arg(name)
            .arg("--scenario")
            .arg(scenario)
            .args(extra)
            // Own process group: a terminal's Ctrl-C reaches the supervisor only, which stops
            // the children in order.
            .process_group(0)
            .spawn()
            .map_err(|source| ChildError::Spawn { path, source })
    })
}
