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

/// A colour on a five-stop approximation of the viridis map, `s ∈ [0, 1]`
/// (hand-written: five stops need no colormap dependency).
pub fn viridis(s: f64) -> RGBColor {
    const STOPS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let s = if s.is_finite() {
        s.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = s * 4.0;
    let k = (x.floor() as usize).min(3);
    let f = x - k as f64;
    let (a, b) = (STOPS[k], STOPS[k + 1]);
    let m = |p: f64, q: f64| (p + (q - p) * f).round() as u8;
    RGBColor(m(a.0, b.0), m(a.1, b.1), m(a.2, b.2))
}

/// One panel of a particle figure: points `(x, y, value)` drawn as dots
/// coloured by `value` on `[0, vmax]` (values above are drawn at `vmax`'s
/// colour), over grey polylines (a lattice's lines, so that a slip shows
/// as a kink) and under a red segment (a fitted axis).
pub struct Panel<'a> {
    /// Panel title.
    pub title: &'a str,
    /// `(x, y, value)`.
    pub points: &'a [(f64, f64, f64)],
    /// Polylines `(x, y)` drawn in grey under the points (may be empty).
    pub lines: &'a [Vec<(f64, f64)>],
    /// A segment drawn in red over the points.
    pub axis: Option<[(f64, f64); 2]>,
}

fn draw_panels<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    panels: &[Panel],
    vmax: f64,
    bar_label: &str,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow::anyhow!("{e}");
    root.fill(&WHITE).map_err(e)?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(e)?;
    let (main, bar) = root.split_horizontally(root.dim_in_pixel().0 - 110);
    let areas = main.split_evenly((1, panels.len().max(1)));
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in panels.iter().flat_map(|p| p.points.iter()) {
        x0 = x0.min(p.0);
        x1 = x1.max(p.0);
        y0 = y0.min(p.1);
        y1 = y1.max(p.1);
    }
    anyhow::ensure!(x1 > x0 && y1 > y0, "nothing to plot");
    let pad = 0.03 * (y1 - y0);
    for (area, p) in areas.iter().zip(panels) {
        let mut chart = ChartBuilder::on(area)
            .caption(p.title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d((x0 - pad)..(x1 + pad), (y0 - pad)..(y1 + pad))
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .label_style(("sans-serif", 12))
            .disable_mesh()
            .draw()
            .map_err(e)?;
        let grey = RGBColor(175, 175, 175);
        chart
            .draw_series(
                p.lines
                    .iter()
                    .map(|l| PathElement::new(l.clone(), grey.stroke_width(1))),
            )
            .map_err(e)?;
        let radius = if p.lines.is_empty() { 3 } else { 2 };
        chart
            .draw_series(
                p.points
                    .iter()
                    .map(|&(x, y, v)| Circle::new((x, y), radius, viridis(v / vmax).filled())),
            )
            .map_err(e)?;
        if let Some([a, b]) = p.axis {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![a, b],
                    RGBColor(220, 30, 30).stroke_width(2),
                )))
                .map_err(e)?;
        }
    }
    // colour bar
    let mut cb = ChartBuilder::on(&bar)
        .margin(20)
        .margin_top(60)
        .y_label_area_size(55)
        .caption(bar_label, ("sans-serif", 13))
        .build_cartesian_2d(0.0..1.0, 0.0..vmax)
        .map_err(e)?;
    cb.configure_mesh()
        .disable_x_axis()
        .disable_mesh()
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(e)?;
    let n = 100;
    cb.draw_series((0..n).map(|k| {
        let a = vmax * k as f64 / n as f64;
        let b = vmax * (k + 1) as f64 / n as f64;
        Rectangle::new(
            [(0.0, a), (1.0, b)],
            viridis((a + b) / (2.0 * vmax)).filled(),
        )
    }))
    .map_err(e)?;
    root.present().map_err(e)?;
    Ok(())
}

/// Writes `stem.png` and `stem.svg` (1100 × 650): side-by-side particle
/// panels coloured by a value on `[0, vmax]`, with a colour bar.
pub fn particle_plot(
    stem: &Path,
    title: &str,
    panels: &[Panel],
    vmax: f64,
    bar_label: &str,
) -> anyhow::Result<()> {
    register_font();
    let vmax = if vmax > 0.0 && vmax.is_finite() {
        vmax
    } else {
        1.0
    };
    let png = stem.with_extension("png");
    draw_panels(
        BitMapBackend::new(&png, (1100, 650)).into_drawing_area(),
        title,
        panels,
        vmax,
        bar_label,
    )?;
    let svg = stem.with_extension("svg");
    draw_panels(
        SVGBackend::new(&svg, (1100, 650)).into_drawing_area(),
        title,
        panels,
        vmax,
        bar_label,
    )?;
    Ok(())
}

fn draw_pareto<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    series: &[(String, Vec<(f64, f64)>)],
    front: &[(f64, f64)],
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow::anyhow!("{e}");
    root.fill(&WHITE).map_err(e)?;
    let all = series.iter().flat_map(|s| s.1.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in all {
        x0 = x0.min(p.0);
        x1 = x1.max(p.0);
        y0 = y0.min(p.1);
        y1 = y1.max(p.1);
    }
    anyhow::ensure!(
        x1 >= x0 && y1 >= y0 && x0 > 0.0 && y0 > 0.0,
        "nothing to plot"
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(
            ((x0 / 1.5)..(x1 * 1.5)).log_scale(),
            ((y0 / 1.5)..(y1 * 1.5)).log_scale(),
        )
        .map_err(e)?;
    // three significant digits: a log axis' ticks print as 0.30000000000000004
    let sig = |v: &f64| format!("{}", format!("{v:.2e}").parse::<f64>().unwrap_or(*v));
    chart
        .configure_mesh()
        .x_desc("wall time (s)")
        .y_desc("error")
        .x_label_formatter(&sig)
        .y_label_formatter(&sig)
        .light_line_style(RGBColor(238, 238, 238))
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(e)?;
    const COLOURS: [RGBColor; 6] = [
        RGBColor(20, 60, 200),
        RGBColor(200, 30, 30),
        RGBColor(30, 140, 30),
        RGBColor(150, 60, 170),
        RGBColor(230, 130, 0),
        RGBColor(0, 150, 160),
    ];
    chart
        .draw_series(LineSeries::new(
            front.iter().copied(),
            RGBColor(90, 90, 90).stroke_width(2),
        ))
        .map_err(e)?
        .label("Pareto front")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RGBColor(90, 90, 90)));
    for (k, (name, pts)) in series.iter().enumerate() {
        let c = COLOURS[k % COLOURS.len()];
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))
            .map_err(e)?
            .label(name.as_str())
            .legend(move |(x, y)| Circle::new((x + 9, y), 4, c.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(e)?;
    root.present().map_err(e)?;
    Ok(())
}

/// Writes `stem.png` and `stem.svg` (900 × 600): the error of every case
/// against its wall time on log–log axes, one colour per method, and the
/// Pareto front (`front`, sorted by wall time) as a grey line.
pub fn pareto_plot(
    stem: &Path,
    title: &str,
    series: &[(String, Vec<(f64, f64)>)],
    front: &[(f64, f64)],
) -> anyhow::Result<()> {
    register_font();
    let png = stem.with_extension("png");
    draw_pareto(
        BitMapBackend::new(&png, (900, 600)).into_drawing_area(),
        title,
        series,
        front,
    )?;
    let svg = stem.with_extension("svg");
    draw_pareto(
        SVGBackend::new(&svg, (900, 600)).into_drawing_area(),
        title,
        series,
        front,
    )?;
    Ok(())
}
