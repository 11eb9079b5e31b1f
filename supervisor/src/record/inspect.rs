//! `supervisor inspect FILE.mcap`: a quick look at a recording without a viewer (like
//! `mcap info`): whether it is complete, the scenario, channels with message counts, the time
//! span and the law switches. An unfinished file (a killed supervisor's) is read up to its last
//! complete chunk and said so.

use std::path::PathBuf;
use std::process::ExitCode;

use tsm_core::Exit;

use super::reader::{read, Recording};
use super::EventKind;

/// Arguments of `supervisor inspect`.
#[derive(clap::Args, Debug, Clone)]
pub struct InspectArgs {
    /// The recording.
    pub file: PathBuf,
}

/// The report `inspect` prints.
pub fn report(rec: &Recording) -> String {
    use std::fmt::Write;
    let mut o = String::new();
    let size = std::fs::metadata(&rec.path).map_or(0, |m| m.len());
    let _ = writeln!(o, "file:      {} ({} bytes)", rec.path.display(), size);
    match &rec.damage {
        None => {
            let _ = writeln!(o, "status:    complete (summary section, chunk and message indexes, footer)");
        }
        Some(d) => {
            let _ = writeln!(o, "status:    UNFINISHED, recovered up to the last complete chunk ({d})");
        }
    }
    let m = |k: &str| rec.metadata.get(k).map_or("?", String::as_str);
    let _ = writeln!(
        o,
        "scenario:  {} ({}, {} joints, dt {} s, law at tick 0: {})",
        m("scenario"),
        m("mode"),
        m("dof"),
        m("dt"),
        m("law")
    );
    let _ = writeln!(o, "machine:   {} ({}, kernel {})", m("machine.hostname"), m("machine.cpu"), m("machine.kernel"));
    match (rec.states.first(), rec.states.last()) {
        (Some(a), Some(b)) => {
            let _ = writeln!(
                o,
                "time span: {} s .. {} s, ticks {} .. {} ({} of {} planned)",
                a.t,
                b.t,
                a.tick,
                b.tick,
                rec.states.len(),
                m("ticks")
            );
        }
        _ => {
            let _ = writeln!(o, "time span: no state messages");
        }
    }
    let _ = writeln!(o, "channels:");
    let _ = writeln!(o, "  {:>3}  {:<14} {:<20} {:<12} {:>9}", "id", "topic", "schema", "encoding", "messages");
    for (id, c) in &rec.channels {
        let _ = writeln!(o, "  {:>3}  {:<14} {:<20} {:<12} {:>9}", id, c.topic, c.schema, c.encoding, c.count);
    }
    let _ = writeln!(o, "scenario.toml attachment: {}", if rec.scenario_text.is_some() { "yes" } else { "no" });
    let switches: Vec<String> = rec
        .switches()
        .map(|e| {
            format!(
                "tick {} (t = {} s): {} -> {}",
                e.tick,
                e.t,
                e.from.as_deref().unwrap_or("?"),
                e.to.as_deref().unwrap_or("?")
            )
        })
        .collect();
    if switches.is_empty() {
        let _ = writeln!(o, "law switches: none");
    } else {
        let _ = writeln!(o, "law switches: {}", switches.len());
        for s in switches {
            let _ = writeln!(o, "  {s}");
        }
    }
    let count = |k: EventKind| rec.events.iter().filter(|e| e.kind == k).count();
    let _ = writeln!(
        o,
        "events: {} faults, {} misses, {} safety stops",
        count(EventKind::Fault),
        count(EventKind::Miss),
        count(EventKind::SafetyStop)
    );
    for e in rec.events.iter().filter(|e| matches!(e.kind, EventKind::Fault | EventKind::SafetyStop)) {
        let _ = writeln!(o, "  tick {}: {}: {}", e.tick, e.kind, e.detail);
    }
    o
}

/// Runs `supervisor inspect`.
pub fn run(args: InspectArgs) -> ExitCode {
    match read(&args.file, true) {
        Ok(rec) => {
            print!("{}", report(&rec));
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(Exit::Usage)
        }
    }
}
