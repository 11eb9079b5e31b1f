//! top's frames: the stack list and the stack view, drawn with ratatui into any backend (the
//! terminal, or a buffer that `--once` prints as plain text).

use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Modifier, Style};
use ratatui::text::Line;
use ratatui::widgets::{Block, Borders, Cell, List, ListItem, ListState, Paragraph, Row, Sparkline, Table};
use ratatui::Frame;

use super::state::{health_name, state_name, History, Snapshot, Spread};
use tsm_wire::ipc::WATCH_EVENTS;

/// One stack of the list.
#[derive(Debug, Clone, PartialEq)]
pub struct StackLine {
    /// Its name.
    pub name: String,
    /// Its state, law, tick and misses, or why it does not answer.
    pub status: Result<Snapshot, Silent>,
}

/// Why a listed stack gives no status.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Silent {
    /// Its supervisor died; its files are left for the next stack to clean up.
    #[error("stale (supervisor dead; cleaned up by the next stack)")]
    Stale,
    /// It did not answer in time.
    #[error("not answering")]
    NotAnswering,
}

/// What the stack view shows beside the snapshot.
#[derive(Debug, Clone, Default)]
pub struct WatchView<'a> {
    /// The stack's name.
    pub name: &'a str,
    /// The latest snapshot, if one came.
    pub snap: Option<&'a Snapshot>,
    /// The round trip's recent history.
    pub history: Option<&'a History>,
    /// The result of the last key's action, or a question.
    pub note: Option<&'a str>,
}

/// Rows the stack view needs for an arm of `dof` joints.
pub fn watch_height(dof: usize) -> u16 {
    // header 4, timing 6, sparkline 5, joints dof + 3 (at least the 2 processes), events, keys.
    (4 + 6 + 5 + dof.max(2) + 3 + WATCH_EVENTS + 2 + 1) as u16
}

/// Rows the stack list needs for `n` stacks.
pub fn list_height(n: usize) -> u16 {
    (n.max(1) + 3 + 1) as u16
}

fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1e3)
}

fn spread_cells(s: &Spread) -> [String; 3] {
    if s.count == 0 {
        return ["-".into(), "-".into(), "-".into()];
    }
    [us(s.p50), us(s.p99), us(s.max)]
}

/// Draws the stack view.
pub fn draw_watch(f: &mut Frame, v: &WatchView) {
    let dof = v.snap.map_or(2, |s| s.abs_e.len());
    let [head, timing, spark, middle, events, keys] = Layout::vertical([
        Constraint::Length(4),
        Constraint::Length(6),
        Constraint::Length(5),
        Constraint::Length((dof.max(2) + 3) as u16),
        Constraint::Length((WATCH_EVENTS + 2) as u16),
        Constraint::Length(1),
    ])
    .areas(f.area());
    let title = match v.snap {
        Some(s) => format!(" tsm-rt top: stack {} ", s.title),
        None => format!(" tsm-rt top: stack {} ", v.name),
    };
    let head_block = Block::default().borders(Borders::ALL).title(title);
    let lines: Vec<Line> = match v.snap {
        Some(s) => vec![
            Line::from(format!(
                "state {}   mode {}   law {}   rate {} Hz",
                state_name(s.state),
                if s.realtime { "realtime" } else { "lockstep" },
                s.law.map_or("?".to_string(), |l| l.to_string()),
                s.rate_hz
            )),
            Line::from(format!(
                "tick {} of {}   misses {} total, {} in the last second{}",
                s.tick,
                s.ticks_total,
                s.misses,
                s.misses_recent,
                match s.last_switch {
                    Some((k, law)) =>
                        format!("   last switch: to {} at tick {k}", law.map_or("?".to_string(), |l| l.to_string())),
                    None => String::new(),
                }
            )),
        ],
        None => vec![Line::from("waiting for the stack's first answer")],
    };
    f.render_widget(Paragraph::new(lines).block(head_block), head);

    let header = Row::new(["", "1 s p50", "1 s p99", "1 s max", "run p50", "run p99", "run max"])
        .style(Style::default().add_modifier(Modifier::BOLD));
    let rows: Vec<Row> = match v.snap {
        Some(s) => [("round trip", &s.roundtrip), ("tick lateness", &s.lateness), ("compute", &s.compute)]
            .into_iter()
            .map(|(name, t)| {
                let mut cells = vec![Cell::from(name)];
                cells.extend(spread_cells(&t.recent).into_iter().map(Cell::from));
                cells.extend(spread_cells(&t.run).into_iter().map(Cell::from));
                Row::new(cells)
            })
            .collect(),
        None => Vec::new(),
    };
    let widths = [
        Constraint::Length(14),
        Constraint::Length(10),
        Constraint::Length(10),
        Constraint::Length(10),
        Constraint::Length(10),
        Constraint::Length(10),
        Constraint::Length(10),
    ];
    f.render_widget(
        Table::new(rows, widths).header(header).block(Block::default().borders(Borders::ALL).title(" timing, µs ")),
        timing,
    );

    let width = spark.width.saturating_sub(2) as usize;
    let data = v.history.map_or_else(Vec::new, |h| h.roundtrip(width));
    let peak = data.iter().copied().max().unwrap_or(0);
    let spark_title =
        format!(" round trip, p99 of the last second, µs: now {}, peak {peak} ", data.last().copied().unwrap_or(0));
    f.render_widget(
        Sparkline::default().data(&data).block(Block::default().borders(Borders::ALL).title(spark_title)),
        spark,
    );

    let [joints, procs] = Layout::horizontal([Constraint::Percentage(55), Constraint::Percentage(45)]).areas(middle);
    let joint_rows: Vec<Row> = v.snap.map_or_else(Vec::new, |s| {
        s.abs_e
            .iter()
            .zip(&s.abs_u)
            .enumerate()
            .map(|(i, (e, u))| Row::new([format!("{}", i + 1), format!("{e:.6}"), format!("{u:.3}")]))
            .collect()
    });
    f.render_widget(
        Table::new(joint_rows, [Constraint::Length(6), Constraint::Length(14), Constraint::Length(12)])
            .header(Row::new(["joint", "|e| rad", "|u| N·m"]).style(Style::default().add_modifier(Modifier::BOLD)))
            .block(Block::default().borders(Borders::ALL).title(" joints, last tick ")),
        joints,
    );
    let proc_rows: Vec<Row> = v.snap.map_or_else(Vec::new, |s| {
        vec![
            Row::new(["plant-proc".to_string(), health_name(s.plant).to_string()]),
            Row::new(["controller-proc".to_string(), health_name(s.controller).to_string()]),
        ]
    });
    f.render_widget(
        Table::new(proc_rows, [Constraint::Length(17), Constraint::Length(10)])
            .block(Block::default().borders(Borders::ALL).title(" processes ")),
        procs,
    );

    let (items, total): (Vec<ListItem>, u64) = match v.snap {
        Some(s) => (
            s.events
                .iter()
                .map(|e| {
                    let kind = if e.law_switch { "law  " } else { "fault" };
                    ListItem::new(format!("tick {:>9}  {kind}  {}", e.tick, e.text))
                })
                .collect(),
            s.events_total,
        ),
        None => (Vec::new(), 0),
    };
    f.render_widget(
        List::new(items)
            .block(Block::default().borders(Borders::ALL).title(format!(" faults and events ({total} so far) "))),
        events,
    );

    let help = "l switch law · s stop the stack · q quit top (the stack runs on)";
    let text = match v.note {
        Some(n) => format!(" {help}   │ {n}"),
        None => format!(" {help}"),
    };
    f.render_widget(Paragraph::new(text), keys);
}

/// Draws the stack list, the `selected` one highlighted.
pub fn draw_list(f: &mut Frame, stacks: &[StackLine], selected: Option<usize>) {
    let [list, keys] = Layout::vertical([Constraint::Min(3), Constraint::Length(1)]).areas(f.area());
    let block = Block::default().borders(Borders::ALL).title(" tsm-rt top: the stacks on this machine ");
    if stacks.is_empty() {
        f.render_widget(
            Paragraph::new("no tsm-rt stacks are running (the list refreshes every second)").block(block),
            list,
        );
    } else {
        let items: Vec<ListItem> = stacks
            .iter()
            .map(|s| {
                ListItem::new(match &s.status {
                    Ok(r) => format!(
                        "{:<32} {:<9} law {:<4} tick {:>10}  misses {:>7}",
                        s.name,
                        state_name(r.state),
                        r.law.map_or("?".to_string(), |l| l.to_string()),
                        r.tick,
                        r.misses
                    ),
                    Err(why) => format!("{:<32} {why}", s.name),
                })
            })
            .collect();
        let mut state = ListState::default().with_selected(selected);
        f.render_stateful_widget(
            List::new(items)
                .block(block)
                .highlight_symbol("▶ ")
                .highlight_style(Style::default().add_modifier(Modifier::REVERSED)),
            list,
            &mut state,
        );
    }
    f.render_widget(Paragraph::new(" ↑/↓ choose · enter watch · q quit"), keys);
}

/// A buffer's text, one line per row, trailing blanks trimmed.
pub fn buffer_text(b: &Buffer) -> String {
    let Rect { width, height, .. } = b.area;
    let mut out = String::new();
    for y in 0..height {
        let line: String = (0..width).map(|x| b[(x, y)].symbol()).collect();
        out.push_str(line.trim_end());
        out.push('\n');
    }
    out
}
