//! Figures for the example programs: line charts and bar charts with error bars, each written as PNG
//! and SVG (plotters, with a font embedded in the binary so nothing is needed from the system).

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

/// Distinct colours for up to six series (colour-blind-safe palette of Wong, 2011).
pub const PALETTE: [RGBColor; 6] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
];

static FONT: Once = Once::new();

/// Registers the embedded font as "sans-serif" (once; every chart of this module does it itself).
pub fn fonts() {
    FONT.call_once(|| {
        // The embedded font is a valid TrueType file; a failure here would be a packaging bug.
        let _ =
            plotters::style::register_font("sans-serif", FontStyle::Normal, ttf_noto_sans::REGULAR);
    });
}

fn err(e: impl std::fmt::Display) -> haptix::Error {
    haptix::Error::Io(std::io::Error::other(format!("plot: {e}")))
}

/// One line of a line chart.
#[derive(Debug, Clone)]
pub struct Series<'a> {
    /// Legend text.
    pub name: &'a str,
    /// (x, y) points.
    pub points: Vec<(f64, f64)>,
    /// Colour.
    pub color: RGBColor,
    /// Dashed instead of solid.
    pub dashed: bool,
}

fn bounds(series: &[Series<'_>]) -> ((f64, f64), (f64, f64)) {
    let mut x = (f64::INFINITY, f64::NEG_INFINITY);
    let mut y = (f64::INFINITY, f64::NEG_INFINITY);
    for s in series {
        for &(a, b) in &s.points {
            if a.is_finite() && b.is_finite() {
                x = (x.0.min(a), x.1.max(a));
                y = (y.0.min(b), y.1.max(b));
            }
        }
    }
    if !x.0.is_finite() {
        return ((0.0, 1.0), (0.0, 1.0));
    }
    let pad = ((y.1 - y.0) * 0.05).max(1e-9);
    ((x.0, x.1.max(x.0 + 1e-9)), (y.0 - pad, y.1 + pad))
}

fn draw_lines<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (xr, yr) = bounds(series);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    for s in series {
        let style = ShapeStyle::from(s.color).stroke_width(2);
        let pts = s.points.iter().copied();
        let anno = if s.dashed {
            chart
                .draw_series(DashedLineSeries::new(pts, 6, 4, style))
                .map_err(|e| e.to_string())?
        } else {
            chart
                .draw_series(LineSeries::new(pts, style))
                .map_err(|e| e.to_string())?
        };
        let c = s.color;
        anno.label(s.name).legend(move |(x, y)| {
            PathElement::new(
                vec![(x, y), (x + 20, y)],
                ShapeStyle::from(c).stroke_width(2),
            )
        });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())
}

/// A bar of a bar chart: label, mean and standard deviation.
pub type Bar<'a> = (&'a str, f64, f64);

fn draw_bars<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    y_label: &str,
    bars: &[Bar<'_>],
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let top = bars.iter().map(|b| b.1 + b.2).fold(0.0, f64::max).max(1e-9) * 1.15;
    let n = bars.len() as f64;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(-0.5..(n - 0.5), 0.0..top)
        .map_err(|e| e.to_string())?;
    let labels: Vec<String> = bars.iter().map(|b| b.0.to_owned()).collect();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(bars.len())
        .x_label_formatter(&|x| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 {
                labels.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_desc(y_label)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    for (i, &(_, mean, sd)) in bars.iter().enumerate() {
        let x = i as f64;
        let c = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(x - 0.3, 0.0), (x + 0.3, mean)],
                c.filled(),
            )))
            .map_err(|e| e.to_string())?;
        let whisker = ShapeStyle::from(BLACK).stroke_width(2);
        chart
            .draw_series([
                PathElement::new(vec![(x, mean - sd), (x, mean + sd)], whisker),
                PathElement::new(vec![(x - 0.1, mean + sd), (x + 0.1, mean + sd)], whisker),
                PathElement::new(vec![(x - 0.1, mean - sd), (x + 0.1, mean - sd)], whisker),
            ])
            .map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())
}

/// The result of a drawing function: plotters' errors, boxed.
pub type FigureResult = Result<(), Box<dyn std::error::Error>>;

/// Draws one figure twice, to `dir/stem.png` and `dir/stem.svg`, with a drawing function per backend
/// (the same generic function, instantiated twice), on a white background.
pub fn write_png_and_svg(
    dir: &Path,
    stem: &str,
    size: (u32, u32),
    draw_svg: &dyn Fn(DrawingArea<SVGBackend<'_>, Shift>) -> FigureResult,
    draw_png: &dyn Fn(DrawingArea<BitMapBackend<'_>, Shift>) -> FigureResult,
) -> FigureResult {
    fonts();
    let png = dir.join(format!("{stem}.png"));
    let svg = dir.join(format!("{stem}.svg"));
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        root.fill(&WHITE)?;
        draw_png(root.clone())?;
        root.present()?;
    }
    let root = SVGBackend::new(&svg, size).into_drawing_area();
    root.fill(&WHITE)?;
    draw_svg(root.clone())?;
    root.present()?;
    Ok(())
}

fn both(
    stem: &Path,
    draw: impl Fn(&Path, bool) -> Result<(), String>,
) -> haptix::Result<Vec<PathBuf>> {
    fonts();
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    draw(&png, false).map_err(err)?;
    draw(&svg, true).map_err(err)?;
    Ok(vec![png, svg])
}

/// Writes a line chart to `stem.png` and `stem.svg`; returns the two paths.
pub fn line_chart(
    stem: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
) -> haptix::Result<Vec<PathBuf>> {
    both(stem, |p, svg| {
        if svg {
            draw_lines(
                SVGBackend::new(p, (960, 540)).into_drawing_area(),
                title,
                x_label,
                y_label,
                series,
            )
        } else {
            draw_lines(
                BitMapBackend::new(p, (960, 540)).into_drawing_area(),
                title,
                x_label,
                y_label,
                series,
            )
        }
    })
}

/// Writes a bar chart with standard-deviation whiskers to `stem.png` and `stem.svg`.
pub fn bar_chart(
    stem: &Path,
    title: &str,
    y_label: &str,
    bars: &[Bar<'_>],
) -> haptix::Result<Vec<PathBuf>> {
    both(stem, |p, svg| {
        if svg {
            draw_bars(
                SVGBackend::new(p, (640, 480)).into_drawing_area(),
                title,
                y_label,
                bars,
            )
        } else {
            draw_bars(
                BitMapBackend::new(p, (640, 480)).into_drawing_area(),
                title,
                y_label,
                bars,
            )
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_png_and_svg_with_content() {
        let dir = tempfile::tempdir().unwrap();
        let s = [Series {
            name: "sine",
            points: (0..100)
                .map(|i| (i as f64 * 0.1, (i as f64 * 0.1).sin()))
                .collect(),
            color: PALETTE[0],
            dashed: false,
        }];
        let files = line_chart(&dir.path().join("lines"), "A sine", "t (s)", "y", &s).unwrap();
        let svg = std::fs::read_to_string(&files[1]).unwrap();
        assert!(
            svg.contains("A sine") && svg.contains("<polyline"),
            "title and the line are in the SVG"
        );
        let png = std::fs::read(&files[0]).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let files = bar_chart(
            &dir.path().join("bars"),
            "Bars",
            "mm",
            &[("K", 1.0, 0.2), ("C", 2.0, 0.3)],
        )
        .unwrap();
        let svg = std::fs::read_to_string(&files[1]).unwrap();
        assert!(
            svg.contains(">\nK\n</text>") && svg.contains(">\nC\n</text>"),
            "bar labels are drawn"
        );
    }
}
