//! Sweep figures (PNG, `plotters`, the font and palette of `offline::plot::style`).
//!
//! | file | content |
//! |---|---|
//! | `impacts_vs_rate.png` | clunk events (left) and largest severity (right) against the x parameter (the tip-in rate when swept, else the first parameter), one line per value of the second swept parameter |
//! | `heatmap_events.png` | clunk events over the first two swept parameters (only with two or more) |
//!
//! Parameters beyond the two drawn are held at their first value (said in the caption).

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::style::{colour, register_embedded_font, FONT};
use crate::offline::calibrate::sweep::{SweepRow, SweepTable};
use crate::offline::calibrate::CalibrateError;

/// The parameter the sweep figures put on the x axis, when swept.
pub const RATE_PARAM: &str = "scenario.tip.rise_rate_nm_per_s";

fn plot_err(path: &Path) -> impl Fn(String) -> CalibrateError + '_ {
    move |message| CalibrateError::Plot {
        path: path.to_owned(),
        message,
    }
}

fn range(values: impl IntoIterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(hi.abs().max(1.0) * 1e-3);
    (lo - pad, hi + pad)
}

/// Which parameters become x and the series/y: (x, second swept parameter).
fn axes(t: &SweepTable) -> (usize, Option<usize>) {
    let params = &t.manifest.grid.params;
    let swept: Vec<usize> = (0..params.len()).filter(|&i| params[i].steps > 1).collect();
    let x = params
        .iter()
        .position(|p| p.name == RATE_PARAM)
        .or_else(|| swept.first().copied())
        .unwrap_or(0);
    let second = swept.iter().copied().find(|&i| i != x);
    (x, second)
}

/// Rows where every parameter but `keep` is at its first value.
fn slice<'t>(t: &'t SweepTable, keep: &[usize]) -> Vec<&'t SweepRow> {
    let params = &t.manifest.grid.params;
    t.rows
        .iter()
        .filter(|r| {
            r.values
                .iter()
                .enumerate()
                .all(|(i, &v)| keep.contains(&i) || v == params[i].value(0))
        })
        .collect()
}

fn held(t: &SweepTable, keep: &[usize]) -> String {
    let parts: Vec<String> = t
        .manifest
        .grid
        .params
        .iter()
        .enumerate()
        .filter(|(i, p)| !keep.contains(i) && p.steps > 1)
        .map(|(_, p)| format!("{} = {}", p.name, p.start))
        .collect();
    if parts.is_empty() {
        String::new()
    } else {
        format!(" ({})", parts.join(", "))
    }
}

/// Draws the figures into `dir`; returns the files written.
pub fn write_sweep_plots(dir: &Path, t: &SweepTable) -> Result<Vec<PathBuf>, CalibrateError> {
    register_embedded_font().map_err(plot_err(dir))?;
    let mut written = Vec::new();
    let path = dir.join("impacts_vs_rate.png");
    draw_lines(&path, t).map_err(plot_err(&path))?;
    written.push(path);
    if let (x, Some(y)) = axes(t) {
        let path = dir.join("heatmap_events.png");
        draw_heatmap(&path, t, x, y).map_err(plot_err(&path))?;
        written.push(path);
    }
    Ok(written)
}

fn draw_lines(path: &Path, t: &SweepTable) -> Result<(), String> {
    let (x, second) = axes(t);
    let params = &t.manifest.grid.params;
    let keep: Vec<usize> = std::iter::once(x).chain(second).collect();
    let rows = slice(t, &keep);
    let series: Vec<f64> = second.map_or_else(|| vec![f64::NAN], |s| params[s].values());
    let root = BitMapBackend::new(path, (1400, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let root = root
        .titled(
            &format!(
                "{}: sweep{}{}",
                t.manifest.name,
                t.manifest
                    .manoeuvre
                    .as_ref()
                    .map_or(String::new(), |m| format!(", {m} events only")),
                held(t, &keep)
            ),
            (FONT, 22),
        )
        .map_err(|e| e.to_string())?;
    let panels = root.split_evenly((1, 2));
    type Pick = fn(&SweepRow) -> f64;
    let picks: [(&str, Pick); 2] = [
        ("clunk events", |r| f64::from(r.metrics.events)),
        ("max severity [J]", |r| r.metrics.max_severity_j),
    ];
    for (area, (label, pick)) in panels.iter().zip(picks) {
        let xr = range(rows.iter().map(|r| r.values[x]));
        let yr = range(rows.iter().map(|r| pick(r)).chain([0.0]));
        let mut chart = ChartBuilder::on(area)
            .caption(label, (FONT, 20))
            .margin(14)
            .x_label_area_size(48)
            .y_label_area_size(80)
            .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc(params[x].name.as_str())
            .y_desc(label)
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 16))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| e.to_string())?;
        for (k, &sv) in series.iter().enumerate() {
            let mut pts: Vec<(f64, f64)> = rows
                .iter()
                .filter(|r| second.is_none_or(|s| r.values[s] == sv))
                .map(|r| (r.values[x], pick(r)))
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let c = colour(k);
            let name = second.map_or_else(
                || "runs".to_owned(),
                |s| format!("{} = {sv}", params[s].name),
            );
            chart
                .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
                .map_err(|e| e.to_string())?
                .label(name)
                .legend(move |(a, b)| {
                    PathElement::new(vec![(a, b), (a + 20, b)], c.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, c.filled())))
                .map_err(|e| e.to_string())?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font((FONT, 13))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .draw()
            .map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())
}

fn heat(f: f64) -> RGBColor {
    // White → orange → dark red.
    let f = f.clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64, t: f64| (a + (b - a) * t).round() as u8;
    if f < 0.5 {
        let t = f * 2.0;
        RGBColor(255, lerp(255.0, 160.0, t), lerp(255.0, 40.0, t))
    } else {
        let t = (f - 0.5) * 2.0;
        RGBColor(
            lerp(255.0, 130.0, t),
            lerp(160.0, 0.0, t),
            lerp(40.0, 20.0, t),
        )
    }
}

fn draw_heatmap(path: &Path, t: &SweepTable, x: usize, y: usize) -> Result<(), String> {
    let params = &t.manifest.grid.params;
    let (px, py) = (&params[x], &params[y]);
    let rows = slice(t, &[x, y]);
    let xs = px.values();
    let ys = py.values();
    let max_events = rows
        .iter()
        .map(|r| r.metrics.events)
        .max()
        .unwrap_or(0)
        .max(1);
    let root = BitMapBackend::new(path, (1000, 800)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "clunk events (0 white … {max_events} dark red){}",
                held(t, &[x, y])
            ),
            (FONT, 20),
        )
        .margin(16)
        .x_label_area_size(56)
        .y_label_area_size(100)
        .build_cartesian_2d(-0.5..xs.len() as f64 - 0.5, -0.5..ys.len() as f64 - 0.5)
        .map_err(|e| e.to_string())?;
    let xf = |v: &f64| {
        xs.get(v.round().max(0.0) as usize)
            .map_or(String::new(), |x| format!("{x}"))
    };
    let yf = |v: &f64| {
        ys.get(v.round().max(0.0) as usize)
            .map_or(String::new(), |y| format!("{y}"))
    };
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(px.name.as_str())
        .y_desc(py.name.as_str())
        .x_labels(xs.len().min(12))
        .y_labels(ys.len().min(12))
        .x_label_formatter(&xf)
        .y_label_formatter(&yf)
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(|e| e.to_string())?;
    let index = |vals: &[f64], v: f64| vals.iter().position(|&w| w == v);
    let cells: Vec<(usize, usize, u32)> = rows
        .iter()
        .filter_map(|r| {
            Some((
                index(&xs, r.values[x])?,
                index(&ys, r.values[y])?,
                r.metrics.events,
            ))
        })
        .collect();
    chart
        .draw_series(cells.iter().map(|&(i, j, n)| {
            let (i, j) = (i as f64, j as f64);
            Rectangle::new(
                [(i - 0.5, j - 0.5), (i + 0.5, j + 0.5)],
                heat(f64::from(n) / f64::from(max_events)).filled(),
            )
        }))
        .map_err(|e| e.to_string())?;
    if xs.len() * ys.len() <= 400 {
        chart
            .draw_series(cells.iter().map(|&(i, j, n)| {
                Text::new(
                    n.to_string(),
                    (i as f64 - 0.1, j as f64 + 0.1),
                    (FONT, 14).into_font().color(&BLACK),
                )
            }))
            .map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())
}
