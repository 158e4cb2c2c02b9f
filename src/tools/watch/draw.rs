//! Drawing: [`draw`], a pure function from a [`WatchState`] to a ratatui
//! frame.
//!
//! The state enters by reference; what leaves is the frame's cells — header,
//! speeds, meshes, health, the drive line (clutches, converter, gear; only
//! for a model that has them), charts, the clunk list and the footer. Nothing is
//! read from the node or the terminal here, so the drawing is tested with
//! ratatui's `TestBackend`.

use ratatui::layout::{Alignment, Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style, Stylize};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Cell, Chart, Dataset, GraphType, Paragraph, Row, Table};
use ratatui::Frame;

use super::state::{range, rpm, DriveView, Health, Link, WatchState};
use super::text::{
    clutch_state_word, contact_name, converter_text, fmt_energy, gear_text, headline,
    no_negative_zero, slip_text,
};
use super::{HISTORY_S, REFRESH};
use crate::telemetry::payload::{
    fault_name, state_name, text_of, CLUTCH_STUCK, CONTACT_COAST, CONTACT_DRIVE, FAULT_NONE,
};

const DIM: Style = Style::new().fg(Color::DarkGray);
const CHART_COLOURS: [Color; 4] = [
    Color::Cyan,
    Color::LightMagenta,
    Color::Yellow,
    Color::Green,
];

fn contact_colour(code: u8) -> Color {
    match code {
        CONTACT_DRIVE => Color::Green,
        CONTACT_COAST => Color::LightBlue,
        _ => Color::Yellow,
    }
}

fn contact_style(code: u8) -> Style {
    Style::new()
        .fg(Color::Black)
        .bg(contact_colour(code))
        .bold()
}

fn health_style(h: &Health) -> Style {
    match h {
        Health::Good => Style::new().fg(Color::Black).bg(Color::Green).bold(),
        Health::Warn(_) => Style::new().fg(Color::Black).bg(Color::Yellow).bold(),
        Health::Bad(_) => Style::new().fg(Color::White).bg(Color::Red).bold(),
    }
}

/// Draws the whole view of `s` into `frame`.
pub fn draw(frame: &mut Frame<'_>, s: &WatchState) {
    let area = frame.area();
    let n_coords = s.coordinates().len().max(2) as u16;
    let n_meshes = s.mesh_names().len().max(1) as u16;
    let drive = s.drive();
    // One line, and only for a model with clutches, a converter or a gearbox.
    let drive_h = u16::from(drive.is_some());
    let top_h = (n_coords
        .max(3 * n_meshes + n_meshes.saturating_sub(1))
        .max(11)
        + 2)
    .min(area.height.saturating_sub(10 + drive_h).max(6));
    let [header, top, drive_area, charts, clunks, footer] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(top_h),
        Constraint::Length(drive_h),
        Constraint::Length(12),
        Constraint::Min(4),
        Constraint::Length(1),
    ])
    .areas(area);
    draw_header(frame, header, s);
    let [speeds, meshes, health] = Layout::horizontal([
        Constraint::Percentage(34),
        Constraint::Percentage(31),
        Constraint::Percentage(35),
    ])
    .areas(top);
    draw_speeds(frame, speeds, s);
    draw_meshes(frame, meshes, s);
    draw_health(frame, health, s);
    if let Some(d) = &drive {
        draw_drive(frame, drive_area, d);
    }
    draw_charts(frame, charts, s);
    draw_clunks(frame, clunks, s);
    draw_footer(frame, footer, s);
}

fn draw_header(frame: &mut Frame<'_>, area: Rect, s: &WatchState) {
    let h = s.health();
    let mut spans = vec![
        Span::styled(" driveline watch ", Style::new().bold().fg(Color::Cyan)),
        Span::styled("│ ", DIM),
        Span::raw("instance "),
        Span::styled(s.instance().to_owned(), Style::new().bold()),
        Span::styled(" │ ", DIM),
    ];
    if let Some(st) = s.status() {
        spans.push(Span::raw(format!(
            "{} on {} · pid {}",
            text_of(&st.config_name),
            text_of(&st.interface),
            st.pid
        )));
        spans.push(Span::styled(" │ ", DIM));
    }
    let head = headline(s);
    spans.push(Span::styled(format!(" {head} "), health_style(&h)));
    match &h {
        Health::Good => spans.push(Span::styled(" healthy", Style::new().fg(Color::Green))),
        // `NODE STOPPED node stopped` would say it twice.
        Health::Warn(r) | Health::Bad(r) if head.to_lowercase().contains(r.as_str()) => {}
        Health::Warn(w) => spans.push(Span::styled(
            format!(" {w}"),
            Style::new().fg(Color::Yellow),
        )),
        Health::Bad(b) => spans.push(Span::styled(format!(" {b}"), Style::new().fg(Color::Red))),
    }
    if let Some(f) = s.frame() {
        spans.push(Span::styled(" │ ", DIM));
        spans.push(Span::raw(format!(
            "frame {} · t {:.3} s",
            f.frame_index, f.sim_time_s
        )));
    }
    if matches!(s.link(), Link::Stopped) {
        if let Some(d) = s.silent_for() {
            spans.push(Span::styled(
                format!(" · silent {:.1} s", d.as_secs_f64()),
                Style::new().fg(Color::Red),
            ));
        }
    }
    frame.render_widget(Paragraph::new(Line::from(spans)), area);
}

fn panel(title: &str) -> Block<'static> {
    Block::bordered()
        .title(Span::styled(format!(" {title} "), Style::new().bold()))
        .border_style(DIM)
}

/// The smallest speed swing a sparkline spreads over its full height, rpm.
const SPARK_MIN_SPAN_RPM: f64 = 1.0;
const SPARK: [char; 8] = ['▁', '▂', '▃', '▄', '▅', '▆', '▇', '█'];

/// A one-line sparkline of `values` in `width` cells (bucket means, scaled
/// to their own range, so the shuffle shows at any speed, but to at least
/// `min_span`, so that noise on a steady speed stays flat).
fn sparkline(values: &[f64], width: usize, min_span: f64) -> String {
    if values.is_empty() || width == 0 {
        return String::new();
    }
    let buckets = width.min(values.len());
    let means: Vec<f64> = (0..buckets)
        .map(|b| {
            let lo = b * values.len() / buckets;
            let hi = ((b + 1) * values.len() / buckets).max(lo + 1);
            values[lo..hi].iter().sum::<f64>() / (hi - lo) as f64
        })
        .collect();
    let (lo, hi) = range(means.iter().copied()).unwrap_or((0.0, 0.0));
    let (lo, span) = if hi - lo >= min_span {
        (lo, hi - lo)
    } else {
        // The middle on a level, not between two, so noise does not flicker.
        let span = min_span.max(f64::MIN_POSITIVE);
        (0.5 * (lo + hi) - span * 3.0 / 7.0, span)
    };
    means
        .iter()
        .map(|v| SPARK[(((v - lo) / span) * 7.0).round().clamp(0.0, 7.0) as usize])
        .collect()
}

fn draw_speeds(frame: &mut Frame<'_>, area: Rect, s: &WatchState) {
    let block = panel(&format!(
        "Speeds · rpm · ± half-swing and trend over {HISTORY_S:.0} s"
    ));
    let Some(f) = s.frame() else {
        frame.render_widget(Paragraph::new(waiting_text(s, "frames")).block(block), area);
        return;
    };
    let names = s.coordinates();
    let name_w = names.iter().map(|n| n.len()).max().unwrap_or(5).min(16) as u16;
    let spark_w = area.width.saturating_sub(name_w + 12 + 10 + 2 + 3) as usize;
    let rows: Vec<Row> = names
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let hist: Vec<f64> = s.history().iter().map(|p| p.rpm[i]).collect();
            let swing = s.rpm_range(i).map_or(0.0, |(lo, hi)| hi - lo);
            Row::new(vec![
                Cell::from(name.clone()),
                Cell::from(Line::from(format!("{:.1} rpm", rpm(f.omega_rad_s[i]))).right_aligned())
                    .style(Style::new().bold()),
                Cell::from(Line::from(format!("±{:.1}", swing / 2.0)).right_aligned()).style(DIM),
                Cell::from(sparkline(&hist, spark_w, SPARK_MIN_SPAN_RPM))
                    .style(Style::new().fg(CHART_COLOURS[i % CHART_COLOURS.len()])),
            ])
        })
        .collect();
    let table = Table::new(
        rows,
        [
            Constraint::Length(name_w),
            Constraint::Length(12),
            Constraint::Length(10),
            Constraint::Fill(1),
        ],
    )
    .block(block);
    frame.render_widget(table, area);
}

fn waiting_text(s: &WatchState, what: &str) -> Vec<Line<'static>> {
    match s.link() {
        Link::NoNode => vec![
            Line::from("no node yet").fg(Color::Red),
            Line::from(format!(
                "waiting for `driveline run --instance {}`",
                s.instance()
            ))
            .style(DIM),
        ],
        _ => vec![Line::from(format!("no {what} received yet")).style(DIM)],
    }
}

/// The lash bar, e.g. `coast ▕·····●····▏ drive`, `width` cells inside.
fn lash_bar(position: Option<f64>, width: usize) -> String {
    let Some(p) = position else {
        return "lash edges not seen yet (no flank contact)".into();
    };
    let width = width.max(3);
    let at = (((p + 1.0) / 2.0) * (width - 1) as f64).round() as usize;
    let inside: String = (0..width)
        .map(|i| if i == at.min(width - 1) { '●' } else { '·' })
        .collect();
    format!("coast ▕{inside}▏ drive")
}

fn draw_meshes(frame: &mut Frame<'_>, area: Rect, s: &WatchState) {
    let block = panel("Meshes · contact and lash");
    if s.frame().is_none() {
        frame.render_widget(Paragraph::new(waiting_text(s, "frames")).block(block), area);
        return;
    }
    let t = s.frame().map_or(0.0, |f| f.sim_time_s);
    // Inside the borders: "  coast ▕" (9), "▏ drive" (7), "  ±0.501 mm" (11).
    let bar_w = (area.width as usize).saturating_sub(2 + 27).clamp(5, 40);
    let mut lines = Vec::new();
    for (i, name) in s.mesh_names().iter().enumerate() {
        let m = &s.meshes()[i];
        if i > 0 {
            lines.push(Line::raw(""));
        }
        lines.push(Line::from(vec![
            Span::styled(format!("{name:<14}"), Style::new().bold()),
            Span::styled(
                format!(" {:^7} ", contact_name(m.contact).to_uppercase()),
                contact_style(m.contact),
            ),
            Span::raw(format!(
                " for {}{:.2} s",
                if m.since_before_watch { "≥" } else { "" },
                (t - m.since_t_s).max(0.0)
            )),
            Span::styled(format!(" · {} clunks", m.clunks), DIM),
        ]));
        lines.push(Line::from(vec![
            Span::raw(format!("  x_rel {:+.3} mm", no_negative_zero(m.x_mm, 3))),
            Span::raw(format!("  v_rel {:+.3} m/s", no_negative_zero(m.v_m_s, 3))),
        ]));
        let bar_style = Style::new().fg(contact_colour(m.contact));
        lines.push(Line::from(vec![
            Span::styled(
                format!("  {}", lash_bar(m.lash_position(), bar_w)),
                bar_style,
            ),
            Span::styled(
                m.half_lash_mm()
                    .map_or(String::new(), |h| format!("  ±{h:.3} mm")),
                DIM,
            ),
        ]));
    }
    frame.render_widget(Paragraph::new(lines).block(block), area);
}

fn clutch_style(code: u8) -> Style {
    let bg = if code == CLUTCH_STUCK {
        Color::Green
    } else {
        Color::Yellow
    };
    Style::new().fg(Color::Black).bg(bg).bold()
}

/// The drive line: `Drive  gear 2 → 3, inertia phase │ converter speed
/// ratio 0.998 │ lockup  STUCK  +0.0 rpm · gear 2 clutch  SLIP-  -95.5 rpm …`.
fn draw_drive(frame: &mut Frame<'_>, area: Rect, d: &DriveView) {
    let mut spans = vec![Span::styled(" Drive ", Style::new().bold())];
    let sep = |spans: &mut Vec<Span<'static>>| spans.push(Span::styled(" │ ", DIM));
    if let Some(g) = &d.gear {
        let style = if g.phase == 0 {
            Style::new().bold()
        } else {
            Style::new().bold().fg(Color::Yellow)
        };
        spans.push(Span::styled(gear_text(g), style));
    }
    if let Some(sr) = d.converter_speed_ratio {
        if d.gear.is_some() {
            sep(&mut spans);
        }
        spans.push(Span::raw(converter_text(sr)));
    }
    for (i, c) in d.clutches.iter().enumerate() {
        if i == 0 {
            if d.gear.is_some() || d.converter_speed_ratio.is_some() {
                sep(&mut spans);
            }
        } else {
            spans.push(Span::styled(" · ", DIM));
        }
        spans.push(Span::raw(format!("{} ", c.label)));
        spans.push(Span::styled(
            format!(" {} ", clutch_state_word(c).to_uppercase()),
            clutch_style(c.state),
        ));
        spans.push(Span::raw(format!(" {}", slip_text(c))));
    }
    frame.render_widget(Paragraph::new(Line::from(spans)), area);
}

fn opt_i32(v: i32, unit: &str) -> String {
    if v < 0 {
        "no".into()
    } else {
        format!("{v}{unit}")
    }
}

fn kv(k: &str, v: String, warn: bool) -> Vec<Span<'static>> {
    vec![
        Span::styled(format!("{k} "), DIM),
        Span::styled(
            v,
            if warn {
                Style::new().fg(Color::Yellow).bold()
            } else {
                Style::new()
            },
        ),
    ]
}

fn health_line(parts: Vec<Vec<Span<'static>>>) -> Line<'static> {
    let mut spans = Vec::new();
    for (i, p) in parts.into_iter().enumerate() {
        if i > 0 {
            spans.push(Span::styled(" · ", DIM));
        }
        spans.extend(p);
    }
    Line::from(spans)
}

fn draw_health(frame: &mut Frame<'_>, area: Rect, s: &WatchState) {
    let block = panel("Health");
    let Some(st) = s.status() else {
        frame.render_widget(Paragraph::new(waiting_text(s, "status")).block(block), area);
        return;
    };
    let (worst_wake, worst_compute) = s.worst_us();
    let budget_pct = if st.frame_period_us > 0.0 {
        100.0 * st.compute_max_us / st.frame_period_us
    } else {
        0.0
    };
    let frames = s.frame_count();
    let bad_fault = st.fault != FAULT_NONE;
    let bus_errors = st.bus_tx_queue_full
        + st.bus_tx_errors
        + st.bus_error_frames
        + st.bus_interface_down
        + st.bus_rx_dropped;
    let lines = vec![
        health_line(vec![
            kv(
                "state",
                state_name(st.node_state).into(),
                st.node_state != 1,
            ),
            kv("fault", fault_name(st.fault).into(), bad_fault),
        ]),
        health_line(vec![
            kv("frame", st.frame_index.to_string(), false),
            kv("sim", format!("{:.3} s", st.sim_time_s), false),
            kv("up", format!("{:.1} s", st.uptime_s), false),
        ]),
        // The status carries the largest values of its last 100 ms; the
        // worst of the run comes from the frames this watch received.
        health_line(vec![kv(
            "wake-up latency",
            format!(
                "{:.0} µs max (run worst {:.0} µs)",
                st.wake_latency_max_us, worst_wake
            ),
            false,
        )]),
        health_line(vec![kv(
            "compute",
            format!(
                "{:.0} µs max = {:.0}% of {:.0} µs (worst {:.0} µs)",
                st.compute_max_us, budget_pct, st.frame_period_us, worst_compute
            ),
            budget_pct > 80.0,
        )]),
        health_line(vec![
            kv("overruns", st.overruns.to_string(), st.overruns > 0),
            kv(
                "skipped",
                st.skipped_frames.to_string(),
                st.skipped_frames > 0,
            ),
            kv(
                "dropped telemetry",
                st.telemetry_dropped.to_string(),
                st.telemetry_dropped > 0,
            ),
            kv("log", st.outbox_dropped.to_string(), st.outbox_dropped > 0),
        ]),
        health_line(vec![
            kv("commands ok", st.commands_accepted.to_string(), false),
            kv(
                "rejected",
                st.commands_rejected.to_string(),
                st.commands_rejected > 0,
            ),
            kv(
                "timeouts",
                st.command_timeouts.to_string(),
                st.command_timeouts > 0,
            ),
        ]),
        health_line(vec![
            kv("bus rx", st.bus_rx_frames.to_string(), false),
            kv("tx", st.bus_tx_frames.to_string(), false),
            kv("unknown ids", st.ignored_unknown_id.to_string(), false),
        ]),
        health_line(vec![
            kv("bus errors", bus_errors.to_string(), bus_errors > 0),
            kv(
                "down",
                st.bus_interface_down.to_string(),
                st.bus_interface_down > 0,
            ),
            kv(
                "reconnects",
                st.bus_reconnects.to_string(),
                st.bus_reconnects > 0,
            ),
        ]),
        health_line(vec![
            kv(
                "watch lost frames",
                frames.lost.to_string(),
                frames.lost > 0,
            ),
            kv("node restarts", s.restarts().to_string(), s.restarts() > 0),
        ]),
        health_line(vec![
            kv(
                "RT: FIFO",
                opt_i32(st.fifo_priority, ""),
                st.fifo_priority < 0,
            ),
            kv("CPU", opt_i32(st.cpu, ""), false),
            kv(
                "mlock",
                if st.memory_locked == 1 { "yes" } else { "no" }.into(),
                st.memory_locked != 1,
            ),
            kv("dma latency", opt_i32(st.cpu_dma_latency_us, " µs"), false),
        ]),
    ];
    frame.render_widget(Paragraph::new(lines).block(block), area);
}

fn axis_labels(lo: f64, hi: f64) -> Vec<Line<'static>> {
    // Enough decimals that the three labels differ.
    let span = (hi - lo).abs();
    let decimals = if span >= 20.0 {
        0
    } else if span >= 2.0 {
        1
    } else if span >= 0.2 {
        2
    } else {
        3
    };
    [lo, 0.5 * (lo + hi), hi]
        .iter()
        .map(|v| Line::from(format!("{v:.decimals$}")))
        .collect()
}

/// Bounds with a margin, never empty (a flat signal gets a small band).
fn padded(lo: f64, hi: f64, min_span: f64) -> [f64; 2] {
    let span = (hi - lo).max(min_span);
    let mid = 0.5 * (lo + hi);
    [mid - 0.55 * span, mid + 0.55 * span]
}

fn time_axis() -> Axis<'static> {
    Axis::default()
        .bounds([-HISTORY_S, 0.0])
        .labels(vec![
            Line::from(format!("−{HISTORY_S:.0} s")),
            Line::from(format!("−{:.1} s", HISTORY_S / 2.0)),
            Line::from("now"),
        ])
        .style(DIM)
}

fn draw_charts(frame: &mut Frame<'_>, area: Rect, s: &WatchState) {
    let coords = s.chart_coords();
    let mut constraints = vec![Constraint::Fill(1); coords.len()];
    constraints.push(Constraint::Fill(1));
    let areas = Layout::horizontal(constraints).split(area);
    let t_now = s.history().back().map_or(0.0, |p| p.t_s);
    let names = s.coordinates();
    for (k, &i) in coords.iter().enumerate() {
        let data: Vec<(f64, f64)> = s
            .history()
            .iter()
            .map(|p| (p.t_s - t_now, p.rpm[i]))
            .collect();
        let (lo, hi) = s.rpm_range(i).unwrap_or((0.0, 1.0));
        let bounds = padded(lo, hi, 1.0);
        let chart = Chart::new(vec![Dataset::default()
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(Style::new().fg(CHART_COLOURS[i % CHART_COLOURS.len()]))
            .data(&data)])
        .block(panel(&format!("{} speed · rpm", names[i])))
        .x_axis(time_axis())
        .y_axis(
            Axis::default()
                .bounds(bounds)
                .labels(axis_labels(bounds[0], bounds[1]))
                .style(DIM),
        );
        frame.render_widget(chart, areas[k]);
    }
    // Relative displacement of every mesh, with the lash edges seen so far:
    // a crossing from one dashed line to the other is a lash traverse.
    let meshes = s.mesh_names();
    let series: Vec<Vec<(f64, f64)>> = (0..meshes.len())
        .map(|m| {
            s.history()
                .iter()
                .map(|p| (p.t_s - t_now, p.x_mm[m]))
                .collect()
        })
        .collect();
    let edge = (0..meshes.len())
        .filter_map(|m| s.meshes()[m].half_lash_mm())
        .fold(0.0_f64, f64::max);
    let edges: Vec<[(f64, f64); 2]> = if edge > 0.0 {
        vec![
            [(-HISTORY_S, edge), (0.0, edge)],
            [(-HISTORY_S, -edge), (0.0, -edge)],
        ]
    } else {
        Vec::new()
    };
    let (lo, hi) =
        range(series.iter().flatten().map(|p| p.1).chain([edge, -edge])).unwrap_or((-1.0, 1.0));
    let bounds = padded(lo, hi, 0.01);
    let mut title = vec![Span::styled(" x_rel · mm ", Style::new().bold())];
    for (m, name) in meshes.iter().enumerate() {
        title.push(Span::styled(
            format!("━ {name} "),
            Style::new().fg(CHART_COLOURS[(m + 2) % CHART_COLOURS.len()]),
        ));
    }
    if edge > 0.0 {
        title.push(Span::styled("•• lash ", DIM));
    }
    let mut datasets: Vec<Dataset> = edges
        .iter()
        .map(|e| {
            Dataset::default()
                .marker(Marker::Dot)
                .graph_type(GraphType::Line)
                .style(DIM)
                .data(e)
        })
        .collect();
    for (m, data) in series.iter().enumerate() {
        datasets.push(
            Dataset::default()
                .marker(Marker::Braille)
                .graph_type(GraphType::Line)
                .style(Style::new().fg(CHART_COLOURS[(m + 2) % CHART_COLOURS.len()]))
                .data(data),
        );
    }
    let chart = Chart::new(datasets)
        .block(Block::bordered().title(Line::from(title)).border_style(DIM))
        .x_axis(time_axis())
        .y_axis(
            Axis::default()
                .bounds(bounds)
                .labels(axis_labels(bounds[0], bounds[1]))
                .style(DIM),
        );
    frame.render_widget(chart, areas[coords.len()]);
}

fn draw_clunks(frame: &mut Frame<'_>, area: Rect, s: &WatchState) {
    let counts = s.clunk_count();
    let title = if s.scroll() > 0 {
        format!(
            "Clunk events · {} received · scrolled back {} (End: follow)",
            counts.received,
            s.scroll()
        )
    } else {
        format!("Clunk events · {} received · newest first", counts.received)
    };
    let block = panel(&title);
    if s.clunks().is_empty() {
        let text = match s.link() {
            Link::NoNode => waiting_text(s, "clunk events"),
            _ => vec![Line::from("no clunk event yet").style(DIM)],
        };
        frame.render_widget(Paragraph::new(text).block(block), area);
        return;
    }
    let max_sev = s
        .clunks()
        .iter()
        .map(|c| c.sample.severity_j)
        .fold(0.0_f64, f64::max);
    let visible = area.height.saturating_sub(3) as usize;
    let mut rows = Vec::new();
    let mut prev_run = None;
    for c in s.clunks().iter().rev().skip(s.scroll()) {
        if rows.len() >= visible {
            break;
        }
        if prev_run.is_some_and(|r| r != c.run) {
            // A table has no spanning cells: the words go in the mesh
            // column, rules in the others.
            let rule = |n: usize| Cell::from("─".repeat(n));
            rows.push(
                Row::new(vec![
                    rule(6),
                    rule(10),
                    Cell::from("node restarted"),
                    rule(6),
                    rule(7),
                    rule(11),
                    rule(10),
                    rule(12),
                    rule(8),
                ])
                .style(Style::new().fg(Color::Yellow)),
            );
        }
        prev_run = Some(c.run);
        let e = &c.sample;
        let frac = if max_sev > 0.0 {
            e.severity_j / max_sev
        } else {
            0.0
        };
        let bar_len = (frac * 12.0).round() as usize;
        let sev_style = if frac > 0.66 {
            Style::new().fg(Color::Red)
        } else if frac > 0.33 {
            Style::new().fg(Color::Yellow)
        } else {
            Style::new().fg(Color::Green)
        };
        rows.push(Row::new(vec![
            Cell::from(Line::from(format!("#{}", e.index)).right_aligned()).style(DIM),
            Cell::from(Line::from(format!("{:.3} s", e.t_s)).right_aligned()),
            Cell::from(s.mesh_name(usize::from(e.mesh))).style(Style::new().bold()),
            Cell::from(e.flank_name()).style(Style::new().fg(contact_colour(e.flank))),
            Cell::from(e.sided_name()),
            Cell::from(Line::from(format!("{:.3} m/s", e.impact_velocity_m_s)).right_aligned()),
            Cell::from(Line::from(fmt_energy(e.severity_j)).right_aligned()).style(sev_style),
            Cell::from("█".repeat(bar_len)).style(sev_style),
            Cell::from(Line::from(e.rebounds.to_string()).right_aligned()),
            Cell::from(e.manoeuvre_name()),
        ]));
    }
    let header = Row::new(vec![
        Cell::from(Line::from("event").right_aligned()),
        Cell::from(Line::from("time").right_aligned()),
        Cell::from("mesh"),
        Cell::from("flank"),
        Cell::from("sides"),
        Cell::from(Line::from("impact v").right_aligned()),
        Cell::from(Line::from("severity").right_aligned()),
        Cell::from(""),
        Cell::from(Line::from("rebounds").right_aligned()),
        Cell::from("manoeuvre"),
    ])
    .style(DIM.add_modifier(Modifier::BOLD));
    let table = Table::new(
        rows,
        [
            Constraint::Length(6),
            Constraint::Length(10),
            Constraint::Length(14),
            Constraint::Length(6),
            Constraint::Length(7),
            Constraint::Length(11),
            Constraint::Length(10),
            Constraint::Length(12),
            Constraint::Length(8),
            Constraint::Length(9),
        ],
    )
    .header(header)
    .column_spacing(2)
    .block(block);
    frame.render_widget(table, area);
}

fn draw_footer(frame: &mut Frame<'_>, area: Rect, s: &WatchState) {
    let counts = s.frame_count();
    let left = Line::from(vec![
        Span::styled(" q", Style::new().bold()),
        Span::styled("/", DIM),
        Span::styled("Esc", Style::new().bold()),
        Span::styled(" quit  ", DIM),
        Span::styled("↑↓ PgUp PgDn", Style::new().bold()),
        Span::styled(" scroll clunks  ", DIM),
        Span::styled("End", Style::new().bold()),
        Span::styled(" follow newest", DIM),
    ]);
    let right = Line::from(format!(
        "watch: {} frames received, {} lost · refresh {:.0} Hz ",
        counts.received,
        counts.lost,
        1.0 / REFRESH.as_secs_f64()
    ))
    .style(DIM)
    .alignment(Alignment::Right);
    frame.render_widget(Paragraph::new(left), area);
    frame.render_widget(Paragraph::new(right), area);
}

#[cfg(test)]
mod tests {
    use std::time::Instant;

    use ratatui::backend::TestBackend;
    use ratatui::Terminal;

    use super::super::fixtures::{clunk, frame, run_for, run_shift_for, status};
    use super::*;

    #[test]
    fn sparkline_spans_its_range() {
        let v: Vec<f64> = (0..100).map(f64::from).collect();
        let line = sparkline(&v, 8, 1.0);
        assert_eq!(line.chars().count(), 8);
        assert!(line.starts_with('▁') && line.ends_with('█'), "{line}");
        // A steady value sits in the middle; noise below the floor stays flat.
        assert_eq!(sparkline(&[5.0; 10], 4, 1.0), "▄▄▄▄");
        assert_eq!(sparkline(&[5.0, 5.02, 5.0, 4.98], 4, 1.0), "▄▄▄▄");
        assert_eq!(sparkline(&[5.0, 5.5, 4.5], 3, 1.0), "▅█▁");
        assert_eq!(lash_bar(Some(-1.0), 5), "coast ▕●····▏ drive");
        assert_eq!(lash_bar(Some(1.0), 5), "coast ▕····●▏ drive");
        assert_eq!(lash_bar(Some(0.0), 5), "coast ▕··●··▏ drive");
    }

    /// The buffer as lines of text.
    pub(crate) fn buffer_text(buf: &ratatui::buffer::Buffer) -> String {
        let a = buf.area;
        (a.y..a.y + a.height)
            .map(|y| {
                (a.x..a.x + a.width)
                    .map(|x| buf[(x, y)].symbol().to_owned())
                    .collect::<String>()
            })
            .collect::<Vec<_>>()
            .join("\n")
    }

    fn render(s: &WatchState, w: u16, h: u16) -> String {
        let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
        t.draw(|f| draw(f, s)).unwrap();
        buffer_text(t.backend().buffer())
    }

    #[test]
    fn the_view_shows_names_states_speeds_and_clunks() {
        let t0 = Instant::now();
        let mut s = run_for(3.0, t0);
        s.fold_clunk(&clunk(0, 1, 1.234), t0);
        let text = render(&s, 160, 45);
        for want in [
            "instance bench1",
            "paper-baseline on in-process",
            " RUNNING ",
            "healthy",
            "turbine",
            "wheel_hub",
            "transmission",
            "final_drive",
            " DRIVE ",
            "1.234 s",
            "coast",
            "double",
            "0.123 m/s",
            "4.50 mJ",
            "turbine speed · rpm",
            "wheel_hub speed · rpm",
            "commands ok 7",
            "watch lost frames 0",
        ] {
            assert!(text.contains(want), "no `{want}` in\n{text}");
        }
        // The newest turbine speed, in rpm.
        let want = format!("{:.1} rpm", rpm(s.frame().unwrap().omega_rad_s[0]));
        assert!(text.contains(&want), "no `{want}` in\n{text}");
    }

    #[test]
    fn the_view_shows_the_gear_the_shift_the_converter_and_the_clutches() {
        let t0 = Instant::now();
        let text = render(&run_shift_for(0.85, t0), 160, 45);
        let line = text
            .lines()
            .find(|l| l.starts_with(" Drive "))
            .unwrap_or_else(|| panic!("no drive line in\n{text}"));
        for want in [
            "gear 2 → 3, inertia phase",
            "converter speed ratio 0.998",
            "lockup  STUCK  +0.0 rpm",
            "gear 2 clutch  SLIP-  -95.5 rpm",
            "gear 3 clutch  SLIP+  +191.0 rpm",
        ] {
            assert!(line.contains(want), "no `{want}` in\n{line}");
        }
        // In gear: the gear alone, and no on-coming clutch.
        let text = render(&run_shift_for(1.5, t0), 160, 45);
        let line = text.lines().find(|l| l.starts_with(" Drive ")).unwrap();
        assert!(line.contains("gear 3 │"), "{line}");
        assert!(!line.contains("gear 2 clutch"), "{line}");
        // A model without any of them has no drive line.
        let text = render(&run_for(1.0, t0), 160, 45);
        assert!(!text.contains(" Drive "), "{text}");
    }

    #[test]
    fn the_view_says_when_there_is_no_node_and_survives_a_small_terminal() {
        let mut s = WatchState::new("lonely");
        s.tick(Instant::now(), false);
        let text = render(&s, 100, 30);
        assert!(text.contains("NO NODE"), "{text}");
        assert!(text.contains("driveline run --instance lonely"), "{text}");
        // Too small for the layout: still draws without panicking, header first.
        let s = run_for(1.0, Instant::now());
        let text = render(&s, 40, 10);
        assert!(text.starts_with(" driveline watch"), "{text}");
        let text = render(&run_shift_for(1.0, Instant::now()), 40, 10);
        assert!(text.starts_with(" driveline watch"), "{text}");
    }

    #[test]
    fn a_restart_separates_the_clunk_list() {
        let t0 = Instant::now();
        let mut s = run_for(1.0, t0);
        s.fold_clunk(&clunk(0, 0, 0.5), t0);
        s.fold_status(&status(99, 0), t0);
        s.fold_clunk(&clunk(0, 1, 0.2), t0);
        s.fold_frame(&frame(0), t0);
        s.tick(t0, true);
        let text = render(&s, 160, 45);
        assert!(text.contains("NODE RESTARTED"), "{text}");
        // The separator row, between the new run's event and the old one's.
        let lines: Vec<&str> = text.lines().collect();
        let sep = lines
            .iter()
            .position(|l| l.contains("──────────  node restarted  ──────"))
            .unwrap_or_else(|| panic!("no separator in\n{text}"));
        assert!(lines[sep - 1].contains("0.200 s"), "{}", lines[sep - 1]);
        assert!(lines[sep + 1].contains("0.500 s"), "{}", lines[sep + 1]);
    }
}
