//! `supervisor wire [--json] [--dof N]`: the wire layouts a foreign process writes against,
//! computed from the sample types themselves (see `docs/WIRE.md`, which a test checks against
//! this output).

use std::process::ExitCode;

use tsm_core::Exit;
use tsm_wire::layout::{wire_layout_for, WireLayout};

/// Arguments of `supervisor wire`.
#[derive(clap::Args, Debug, Clone)]
pub struct WireArgs {
    /// Print JSON (services, types, fields with offsets and sizes) instead of Markdown tables.
    #[arg(long)]
    pub json: bool,
    /// Joints of the arm (the per-DOF samples' layouts and type names depend on it).
    #[arg(long, default_value_t = 2)]
    pub dof: usize,
}

/// The Markdown tables of `docs/WIRE.md` for this layout.
pub fn markdown(w: &WireLayout) -> String {
    let mut out = String::new();
    out.push_str(&format!("Layout version {}, {} joints.\n\n", w.layout_version, w.dof));
    out.push_str("| service | payload | direction | max publishers | max subscribers | max nodes | history | subscriber buffer | max borrowed | safe overflow |\n");
    out.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
    for s in &w.services {
        let q = &s.qos;
        out.push_str(&format!(
            "| `{}` | `{}` | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            s.name,
            s.payload,
            s.direction,
            q.max_publishers,
            q.max_subscribers,
            q.max_nodes,
            q.history_size,
            q.subscriber_max_buffer_size,
            q.subscriber_max_borrowed_samples,
            q.safe_overflow
        ));
    }
    for t in &w.types {
        out.push_str(&format!(
            "\n#### `{}` — iceoryx2 type name `{}`, {} bytes, align {}\n\n",
            t.name, t.type_name, t.size, t.align
        ));
        out.push_str("| field | offset | size | type | unit |\n|---|---|---|---|---|\n");
        for f in &t.fields {
            out.push_str(&format!("| `{}` | {} | {} | `{}` | {} |\n", f.name, f.offset, f.size, f.ty, f.unit));
        }
    }
    out
}

/// Runs `supervisor wire`.
pub fn run(args: WireArgs) -> ExitCode {
    let Some(w) = wire_layout_for(args.dof) else {
        eprintln!("error: --dof: {} joints: tsm-rt is built for 1 to {}", args.dof, tsm_core::dof::MAX_DOF);
        return ExitCode::from(Exit::Usage);
    };
    if args.json {
        match serde_json::to_string_pretty(&w) {
            Ok(text) => println!("{text}"),
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(Exit::Fault);
            }
        }
    } else {
        print!("{}", markdown(&w));
    }
    ExitCode::SUCCESS
}
