//! `supervisor top`: a terminal monitor of a running stack (ratatui).
//!
//! It reads what the supervisor already has, over the stack's control service: a WATCH request
//! every `--interval` (the supervisor answers from the records it drains, so the children's
//! loops do no more work), and the same SWITCH and STOP requests as `supervisor switch` and
//! `supervisor stop` for the keys `l` and `s`. Without `--name` it first lists the stacks of
//! the machine. When the stack ends, top leaves and says how the run ended: the typed outcome
//! of its summary.json, with the run's exit code. The terminal is restored on every exit: `q`,
//! Ctrl-C, SIGINT, SIGTERM, the stack ending, a panic.

pub mod link;
pub mod state;
pub mod view;

use std::process::ExitCode;
use std::sync::mpsc::{channel, Receiver, TryRecvError};
use std::time::{Duration, Instant};

use ratatui::backend::{Backend, TestBackend};
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use ratatui::Terminal;
use tsm_core::{Exit, LawId};
use tsm_wire::ipc::{self, ControlRequest, LawCode, RequestKind, ResponseStatus};
use tsm_wire::stack::list_stacks;

use self::link::{Gone, Link, TopError};
use self::state::{Ending, History, Snapshot};
use self::view::{Silent, StackLine, WatchView};
use crate::client::{self, ClientError};

/// Arguments of `supervisor top`.
#[derive(clap::Args, Debug, Clone)]
pub struct TopArgs {
    /// The stack to watch (default: choose from the stacks on this machine).
    #[arg(long)]
    pub name: Option<String>,
    /// Refresh interval, ms.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(10..=60_000))]
    pub interval: u64,
    /// Print one frame as plain text and exit (the stack list without `--name`).
    #[arg(long)]
    pub once: bool,
}

/// How long one WATCH may take.
const ANSWER: Duration = Duration::from_secs(1);

/// Width of a `--once` frame.
const ONCE_WIDTH: u16 = 100;

/// Runs `supervisor top`.
pub fn run(args: TopArgs) -> ExitCode {
    let result = if args.once { once(&args) } else { interactive(&args) };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(Exit::Usage)
        }
    }
}

/// The stacks on this machine with their status.
fn stack_lines() -> Result<Vec<StackLine>, TopError> {
    let names = list_stacks().map_err(|e| {
        link::owner_of("").map_or(TopError::Stack(e), |uid| TopError::OtherUser { name: "*".into(), uid })
    })?;
    Ok(names
        .into_iter()
        .map(|name| {
            let req = ControlRequest { kind: RequestKind::WATCH, law: LawCode::default() };
            let status = match client::request(&name, req, Duration::from_millis(300)) {
                Ok(r) => Ok(Snapshot::of(&r)),
                Err(_) => Err(match link::gone(&name) {
                    Gone::Died => Silent::Stale,
                    _ => Silent::NotAnswering,
                }),
            };
            StackLine { name, status }
        })
        .collect())
}

fn once(args: &TopArgs) -> Result<ExitCode, TopError> {
    let text = match &args.name {
        None => {
            let stacks = stack_lines()?;
            render(ONCE_WIDTH, view::list_height(stacks.len()), |f| view::draw_list(f, &stacks, None))
        }
        Some(name) => {
            let link = Link::open(name)?;
            let r = link.ask(RequestKind::WATCH, LawCode::default(), ANSWER)?;
            let snap = Snapshot::of(&r);
            let mut history = History::default();
            history.push(&snap);
            let v = WatchView { name, snap: Some(&snap), history: Some(&history), note: None };
            render(ONCE_WIDTH, view::watch_height(snap.abs_e.len()), |f| view::draw_watch(f, &v))
        }
    };
    print!("{text}");
    Ok(ExitCode::SUCCESS)
}

/// One frame of `width` × `height` as text.
fn render(width: u16, height: u16, draw: impl FnOnce(&mut ratatui::Frame)) -> String {
    let mut t = Terminal::new(TestBackend::new(width, height)).expect("a test backend");
    t.draw(draw).expect("a test backend draws");
    view::buffer_text(t.backend().buffer())
}

/// A key press, if one came within `wait`.
fn key_within(wait: Duration) -> Option<KeyEvent> {
    if !event::poll(wait).unwrap_or(false) {
        return None;
    }
    match event::read() {
        Ok(Event::Key(k)) if k.kind != KeyEventKind::Release => Some(k),
        _ => None,
    }
}

fn is_quit(k: &KeyEvent) -> bool {
    matches!(k.code, KeyCode::Char('q') | KeyCode::Esc)
        || (k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL))
}

/// What the interactive session ended with, printed after the terminal is restored.
enum Left {
    /// `q` with the stack still running.
    Running(String),
    /// The stack ended under top.
    Ended(String, Ending),
    /// Quit from the list.
    List,
}

fn interactive(args: &TopArgs) -> Result<ExitCode, TopError> {
    tsm_runtime::signals::install();
    // A NAME with no stack is refused before the terminal is taken.
    let first = match &args.name {
        Some(n) => Some(Link::open(n)?),
        None => None,
    };
    let mut terminal = ratatui::try_init().map_err(TopError::Terminal)?;
    let interval = Duration::from_millis(args.interval);
    let left = session(&mut terminal, first, interval);
    ratatui::restore();
    match left? {
        Left::Running(name) => {
            println!("top: left `{name}` running");
            Ok(ExitCode::SUCCESS)
        }
        Left::Ended(name, e) => {
            println!("top: stack `{name}` ended: {}", e.describe());
            Ok(ExitCode::from(e.exit()))
        }
        Left::List => Ok(ExitCode::SUCCESS),
    }
}

fn session<B: Backend>(t: &mut Terminal<B>, first: Option<Link>, interval: Duration) -> Result<Left, TopError> {
    let link = match first {
        Some(l) => l,
        None => match pick(t)? {
            Some(l) => l,
            None => return Ok(Left::List),
        },
    };
    Ok(match watch(t, &link, interval)? {
        WatchEnd::Quit => Left::Running(link.name().to_string()),
        WatchEnd::Ended(e) => Left::Ended(link.name().to_string(), e),
    })
}

/// The stack list until one is chosen (`None`: quit).
fn pick<B: Backend>(t: &mut Terminal<B>) -> Result<Option<Link>, TopError> {
    let mut stacks = stack_lines()?;
    let mut selected = 0_usize;
    let mut refreshed = Instant::now();
    loop {
        if tsm_runtime::signals::stop_requested() {
            return Ok(None);
        }
        let sel = (!stacks.is_empty()).then_some(selected.min(stacks.len() - 1));
        let _ = t.draw(|f| view::draw_list(f, &stacks, sel));
        if let Some(k) = key_within(Duration::from_millis(100)) {
            match k.code {
                _ if is_quit(&k) => return Ok(None),
                KeyCode::Up | KeyCode::Char('k') => selected = selected.saturating_sub(1),
                KeyCode::Down | KeyCode::Char('j') => selected = (selected + 1).min(stacks.len().saturating_sub(1)),
                KeyCode::Enter => {
                    if let Some(s) = sel.and_then(|i| stacks.get(i)) {
                        if let Ok(l) = Link::open(&s.name) {
                            return Ok(Some(l));
                        }
                    }
                }
                _ => {}
            }
        }
        if refreshed.elapsed() >= Duration::from_secs(1) {
            stacks = stack_lines()?;
            refreshed = Instant::now();
        }
    }
}

enum WatchEnd {
    /// `q` or Ctrl-C: the stack runs on.
    Quit,
    /// The stack ended.
    Ended(Ending),
}

/// A request running in its own thread (a switch waits for its tick; a stop for its answer).
enum Job {
    Switch(LawId, Receiver<Result<ipc::ControlResponse, ClientError>>),
    Stop(Receiver<Result<ipc::ControlResponse, ClientError>>),
}

fn spawn_request(
    name: &str,
    req: ControlRequest,
    timeout: Duration,
) -> Receiver<Result<ipc::ControlResponse, ClientError>> {
    let (tx, rx) = channel();
    let name = name.to_string();
    std::thread::spawn(move || {
        let _ = tx.send(client::request(&name, req, timeout));
    });
    rx
}

fn watch<B: Backend>(t: &mut Terminal<B>, link: &Link, interval: Duration) -> Result<WatchEnd, TopError> {
    let mut snap: Option<Snapshot> = None;
    let mut history = History::default();
    let mut note: Option<String> = None;
    let mut confirm_stop = false;
    let mut job: Option<Job> = None;
    let mut next_poll = Instant::now();
    loop {
        if tsm_runtime::signals::stop_requested() {
            return Ok(WatchEnd::Quit);
        }
        if Instant::now() >= next_poll {
            next_poll = Instant::now() + interval;
            match link.ask(RequestKind::WATCH, LawCode::default(), ANSWER) {
                Ok(r) => {
                    let s = Snapshot::of(&r);
                    history.push(&s);
                    snap = Some(s);
                }
                Err(TopError::NoAnswer(_)) | Err(TopError::Send { .. }) => match link.gone() {
                    Gone::Busy => note = Some("the stack does not answer (writing its outputs?)".into()),
                    Gone::Ended => {
                        return Ok(WatchEnd::Ended(snap.as_ref().map_or(Ending::Died, |s| Ending::read(&s.out_dir))))
                    }
                    Gone::Died => return Ok(WatchEnd::Ended(Ending::Died)),
                },
                Err(e) => return Err(e),
            }
        }
        if let Some(j) = &job {
            let (done, text) = match j {
                Job::Switch(law, rx) => match rx.try_recv() {
                    Ok(Ok(r)) if r.status == ResponseStatus::ALREADY_ACTIVE => {
                        (true, format!("{law} is already active"))
                    }
                    Ok(Ok(r)) if r.status.is_success() => {
                        (true, format!("switched to {law} at tick {}", r.switch_tick))
                    }
                    Ok(Ok(r)) => (true, format!("switch to {law} refused: {}", ipc::get_text(&r.message))),
                    Ok(Err(e)) => (true, format!("switch to {law} failed: {e}")),
                    Err(TryRecvError::Empty) => (false, format!("switching to {law}…")),
                    Err(TryRecvError::Disconnected) => (true, "the switch request was lost".into()),
                },
                Job::Stop(rx) => match rx.try_recv() {
                    Ok(Ok(r)) => (true, format!("stopping after tick {}", r.tick)),
                    Ok(Err(e)) => (true, format!("stop failed: {e}")),
                    Err(TryRecvError::Empty) => (false, "stopping…".into()),
                    Err(TryRecvError::Disconnected) => (true, "the stop request was lost".into()),
                },
            };
            note = Some(text);
            if done {
                job = None;
            }
        }
        let v = WatchView { name: link.name(), snap: snap.as_ref(), history: Some(&history), note: note.as_deref() };
        let _ = t.draw(|f| view::draw_watch(f, &v));
        let wait = next_poll.saturating_duration_since(Instant::now());
        let Some(k) = key_within(wait.max(Duration::from_millis(1))) else { continue };
        if confirm_stop {
            confirm_stop = false;
            if matches!(k.code, KeyCode::Char('y') | KeyCode::Char('Y')) {
                let req = ControlRequest { kind: RequestKind::STOP, law: LawCode::default() };
                job = Some(Job::Stop(spawn_request(link.name(), req, ANSWER)));
                note = Some("stopping…".into());
            } else {
                note = Some("stop cancelled".into());
            }
            continue;
        }
        match k.code {
            _ if is_quit(&k) => return Ok(WatchEnd::Quit),
            KeyCode::Char('l') if job.is_none() => {
                let Some(law) = snap.as_ref().and_then(|s| s.law).map(LawId::other) else { continue };
                let req = ControlRequest { kind: RequestKind::SWITCH, law: LawCode::of(law) };
                job = Some(Job::Switch(law, spawn_request(link.name(), req, Duration::from_secs(5))));
                note = Some(format!("switching to {law}…"));
            }
            KeyCode::Char('s') if job.is_none() => {
                confirm_stop = true;
                note = Some(format!("stop stack `{}`? y stops it, any other key cancels", link.name()));
            }
            _ => {}
        }
    }
}
