//! `seabo info --plot`: SEABO return against true return, one point per episode (PNG).

use std::path::Path;

use anyhow::{anyhow, Context, Result};
use plotters::prelude::*;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSansMono.ttf");

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

fn span(v: &[f64]) -> (f64, f64) {
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let pad = ((hi - lo) * 0.05).max(1e-9);
    (lo - pad, hi + pad)
}

/// A tick label with as many decimals as the axis span needs (the bundled font draws "." wide).
fn tick(v: f64, span: f64) -> String {
    let decimals = if span >= 20.0 {
        0
    } else if span >= 2.0 {
        1
    } else {
        3
    };
    format!("{v:.decimals$}")
}

/// Draws `seabo_returns` (y) against `true_returns` (x) into a 900x700 PNG at `path`.
pub fn returns_scatter(
    path: &Path,
    title: &str,
    true_returns: &[f64],
    seabo_returns: &[f64],
    spearman: f64,
) -> Result<()> {
    register_font();
    if true_returns.is_empty() {
        return Err(anyhow!("nothing to plot: the dataset has no episodes"));
    }
    let draw = || -> std::result::Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::new(path, (900, 700)).into_drawing_area();
        root.fill(&WHITE)?;
        let (x0, x1) = span(true_returns);
        let (y0, y1) = span(seabo_returns);
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("{title}  (Spearman {spearman:.3}, {} episodes)", true_returns.len()), ("sans-serif", 20))
            .margin(20)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc("true return (dataset rewards)")
            .y_desc("SEABO return")
            .x_label_formatter(&|v| tick(*v, x1 - x0))
            .y_label_formatter(&|v| tick(*v, y1 - y0))
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 17))
            .draw()?;
        chart.draw_series(
            true_returns.iter().zip(seabo_returns).map(|(&x, &y)| Circle::new((x, y), 3, BLUE.mix(0.6).filled())),
        )?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow!("{e}")).with_context(|| format!("cannot draw {}", path.display()))
}
