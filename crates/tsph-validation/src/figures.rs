//! Figures drawn by the project (PNG and SVG), with an embedded font so that
//! they render on a machine with no fonts installed.

use plotters::prelude::*;
use std::path::Path;

/// DejaVu Sans (Debian `fonts-dejavu-core`, free licence in
/// `assets/DejaVuSans-LICENSE.txt`), registered once as "sans-serif".
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // A failure leaves plotters without a font and its text calls then
        // error, which the callers report; the bytes are a valid TTF.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// One curve of a figure: name, points, colour, dashed or solid.
pub struct Curve<'a> {
    /// Legend text.
    pub name: &'a str,
    /// `(x, y)` points.
    pub points: &'a [(f64, f64)],
    /// Colour.
    pub color: RGBColor,
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    curves: &[Curve],
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let pts = curves
        .iter()
        .flat_map(|c| c.points.iter())
        .filter(|p| p.0.is_finite() && p.1.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for p in pts {
        x0 = x0.min(p.0);
        x1 = x1.max(p.0);
        y0 = y0.min(p.1);
        y1 = y1.max(p.1);
    }
    anyhow::ensure!(x1 > x0 && y1 >= y0, "nothing to plot");
    let pad = 0.05 * (y1 - y0).max(1e-300);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc(xlabel)
        .y_desc(ylabel)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    for c in curves {
        let color = c.color;
        chart
            .draw_series(LineSeries::new(
                c.points.iter().copied().filter(|p| p.1.is_finite()),
                color.stroke_width(2),
            ))
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .label(c.name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

/// Writes `stem.png` and `stem.svg` (800 × 500) with the given curves.
pub fn line_plot(
    stem: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    curves: &[Curve],
) -> anyhow::Result<()> {
    register_font();
    let png = stem.with_extension("png");
    draw(
        BitMapBackend::new(&png, (800, 500)).into_drawing_area(),
        title,
        xlabel,
        ylabel,
        curves,
    )?;
    let svg = stem.with_extension("svg");
    draw(
        SVGBackend::new(&svg, (800, 500)).into_drawing_area(),
        title,
        xlabel,
        ylabel,
        curves,
    )?;
    Ok(())
}
