//! Figures as SVG and PNG (plotters). Text is rendered with DejaVu Sans
//! embedded in the binary (plotters' `ab_glyph` feature), so PNGs get labels
//! on machines without any system font. Both files are written atomically.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::env::Trajectory;
use crate::error::AgentError;
use crate::output::Outputs;
use crate::stats::quantile;

const FONT: &str = "sans-serif";
static REGISTER: Once = Once::new();

fn register_fonts() {
    REGISTER.call_once(|| {
        // The embedded fonts are valid TrueType files; a failure here would
        // only lose text, so it is logged rather than fatal.
        for (style, bytes) in [
            (FontStyle::Normal, dejavu::sans::regular()),
            (FontStyle::Bold, dejavu::sans::bold()),
        ] {
            if plotters::style::register_font(FONT, style, bytes).is_err() {
                log::warn!("could not register the embedded DejaVu Sans font");
            }
        }
    });
}

type DrawResult = Result<(), String>;

/// A figure that can be drawn on any plotters backend.
trait Figure {
    fn size(&self) -> (u32, u32) {
        (900, 600)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult;
}

/// Write `<stem>.svg` and `<stem>.png`.
fn render<F: Figure>(out: &dyn Outputs, stem: &Path, fig: &F) -> Result<(), AgentError> {
    register_fonts();
    let svg_path = stem.with_extension("svg");
    let png_path = stem.with_extension("png");
    let err = |p: &Path, m: String| AgentError::Plot {
        path: p.display().to_string(),
        message: m,
    };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, fig.size()).into_drawing_area();
        fig.draw(&root).map_err(|m| err(&svg_path, m))?;
        root.present().map_err(|e| err(&svg_path, e.to_string()))?;
    }
    out.write(&svg_path, svg.as_bytes())?;
    // The encoder writes the temporary by path.
    out.write_via(&png_path, &mut |tmp| {
        let root = BitMapBackend::new(tmp, fig.size()).into_drawing_area();
        fig.draw(&root).map_err(|m| err(&png_path, m))?;
        root.present().map_err(|e| err(&png_path, e.to_string()))
    })
}

fn e2s<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

fn finite_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-6);
    (lo - pad, hi + pad)
}

struct Lines<'a> {
    title: &'a str,
    xlabel: &'a str,
    ylabel: &'a str,
    series: &'a [(String, Vec<(f64, f64)>)],
    hlines: &'a [(String, f64)],
}

impl Figure for Lines<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        root.fill(&WHITE).map_err(e2s)?;
        let (x0, x1) = finite_range(self.series.iter().flat_map(|s| s.1.iter().map(|p| p.0)));
        let (y0, y1) = finite_range(
            self.series
                .iter()
                .flat_map(|s| s.1.iter().map(|p| p.1))
                .chain(self.hlines.iter().map(|h| h.1)),
        );
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, (FONT, 24))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(e2s)?;
        chart
            .configure_mesh()
            .x_desc(self.xlabel)
            .y_desc(self.ylabel)
            .label_style((FONT, 15))
            .draw()
            .map_err(e2s)?;
        for (i, (name, pts)) in self.series.iter().enumerate() {
            // The first series is the headline one: thick; the others thin.
            let color = PALETTE[i % PALETTE.len()];
            let style = if i == 0 {
                color.stroke_width(3)
            } else {
                color.mix(0.45).stroke_width(1)
            };
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), style))
                .map_err(e2s)?
                .label(name.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
        }
        for (i, (name, y)) in self.hlines.iter().enumerate() {
            let style = BLACK.mix(0.8 - 0.3 * i as f64).stroke_width(2);
            let y = *y;
            chart
                .draw_series(DashedLineSeries::new(vec![(x0, y), (x1, y)], 8, 6, style))
                .map_err(e2s)?
                .label(name.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT, 14))
            .draw()
            .map_err(e2s)
    }
}

/// Line plot of `series` (first one emphasised) with labelled horizontal
/// reference lines.
pub fn lines(
    out: &dyn Outputs,
    stem: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[(String, Vec<(f64, f64)>)],
    hlines: &[(String, f64)],
) -> Result<(), AgentError> {
    render(
        out,
        stem,
        &Lines {
            title,
            xlabel,
            ylabel,
            series,
            hlines,
        },
    )
}

struct Behaviour<'a> {
    panels: &'a [(String, &'a Trajectory, f64)],
    columns: &'a [String],
    metric_name: &'a str,
}

impl Figure for Behaviour<'_> {
    fn size(&self) -> (u32, u32) {
        (1000, 280 * self.panels.len().max(1) as u32)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        root.fill(&WHITE).map_err(e2s)?;
        let areas = root.split_evenly((self.panels.len().max(1), 1));
        let (y0, y1) = finite_range(
            self.panels
                .iter()
                .flat_map(|p| self.columns.iter().flat_map(|c| p.1.column(c))),
        );
        for (area, (title, traj, metric)) in areas.iter().zip(self.panels) {
            let t = traj.column("t");
            let (x0, x1) = finite_range(t.iter().copied());
            let mut chart = ChartBuilder::on(area)
                .caption(
                    format!("{title}: {} {metric:.4}", self.metric_name),
                    (FONT, 18),
                )
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(60)
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(e2s)?;
            chart
                .configure_mesh()
                .x_desc("time, s")
                .label_style((FONT, 13))
                .draw()
                .map_err(e2s)?;
            for (i, c) in self.columns.iter().enumerate() {
                // Blue and red first (the feeder's APL and RPL, as before).
                const ORDER: [usize; 6] = [0, 3, 1, 2, 4, 5];
                let style = PALETTE[ORDER[i % ORDER.len()]].stroke_width(2);
                let ys = traj.column(c);
                chart
                    .draw_series(LineSeries::new(
                        t.iter().copied().zip(ys.iter().copied()),
                        style,
                    ))
                    .map_err(e2s)?
                    .label(c.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font((FONT, 13))
                .draw()
                .map_err(e2s)?;
        }
        Ok(())
    }
}

/// The paper's "system behaviour" figure: the `columns` (for the feeder APL
/// and RPL) over time, one panel per trajectory, on a shared axis; each
/// panel's title gives the episode's metric.
pub fn behaviour(
    out: &dyn Outputs,
    stem: &Path,
    panels: &[(String, &Trajectory, f64)],
    columns: &[String],
    metric_name: &str,
) -> Result<(), AgentError> {
    render(
        out,
        stem,
        &Behaviour {
            panels,
            columns,
            metric_name,
        },
    )
}

struct Boxes<'a> {
    title: &'a str,
    ylabel: &'a str,
    groups: &'a [(String, Vec<f64>)],
}

impl Figure for Boxes<'_> {
    fn size(&self) -> (u32, u32) {
        ((200 + 140 * self.groups.len() as u32).max(600), 600)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        root.fill(&WHITE).map_err(e2s)?;
        let n = self.groups.len().max(1);
        let (y0, y1) = finite_range(self.groups.iter().flat_map(|g| g.1.iter().copied()));
        let labels: Vec<String> = self.groups.iter().map(|g| g.0.clone()).collect();
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, (FONT, 24))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(-0.5f64..(n as f64 - 0.5), y0..y1)
            .map_err(e2s)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n)
            .x_label_formatter(&|x| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 {
                    labels.get(i as usize).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .y_desc(self.ylabel)
            .label_style((FONT, 14))
            .draw()
            .map_err(e2s)?;
        for (i, (_, xs)) in self.groups.iter().enumerate() {
            if xs.is_empty() {
                continue;
            }
            let c = i as f64;
            let color = PALETTE[i % PALETTE.len()];
            let (q1, q2, q3) = (quantile(xs, 0.25), quantile(xs, 0.5), quantile(xs, 0.75));
            let iqr = q3 - q1;
            // Tukey whiskers: furthest data within 1.5 IQR of the box.
            let lo = xs
                .iter()
                .copied()
                .filter(|&x| x >= q1 - 1.5 * iqr)
                .fold(f64::INFINITY, f64::min);
            let hi = xs
                .iter()
                .copied()
                .filter(|&x| x <= q3 + 1.5 * iqr)
                .fold(f64::NEG_INFINITY, f64::max);
            let w = 0.3;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(c - w, q1), (c + w, q3)],
                    color.mix(0.3).filled(),
                )))
                .map_err(e2s)?;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(c - w, q1), (c + w, q3)],
                    color.stroke_width(2),
                )))
                .map_err(e2s)?;
            let line =
                |a: (f64, f64), b: (f64, f64), s: ShapeStyle| PathElement::new(vec![a, b], s);
            chart
                .draw_series([
                    line((c - w, q2), (c + w, q2), BLACK.stroke_width(3)),
                    line((c, q3), (c, hi), color.stroke_width(2)),
                    line((c, q1), (c, lo), color.stroke_width(2)),
                    line((c - w / 2.0, hi), (c + w / 2.0, hi), color.stroke_width(2)),
                    line((c - w / 2.0, lo), (c + w / 2.0, lo), color.stroke_width(2)),
                ])
                .map_err(e2s)?;
            chart
                .draw_series(
                    xs.iter()
                        .filter(|&&x| x < lo || x > hi)
                        .map(|&x| Circle::new((c, x), 3, color.stroke_width(1))),
                )
                .map_err(e2s)?;
        }
        Ok(())
    }
}

/// Box plots (median, quartiles, Tukey whiskers, outliers) side by side.
pub fn boxplot(
    out: &dyn Outputs,
    stem: &Path,
    title: &str,
    ylabel: &str,
    groups: &[(String, Vec<f64>)],
) -> Result<(), AgentError> {
    render(
        out,
        stem,
        &Boxes {
            title,
            ylabel,
            groups,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figures_are_written_as_svg_and_png_with_text() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("box");
        boxplot(
            &crate::output::Files,
            &stem,
            "Test MSE",
            "episode MSE",
            &[
                ("a".into(), vec![1.0, 2.0, 3.0, 10.0]),
                ("b".into(), vec![2.0, 2.5]),
            ],
        )
        .unwrap();
        let svg = std::fs::read_to_string(dir.path().join("box.svg")).unwrap();
        assert!(svg.contains("Test MSE"));
        let png = std::fs::read(dir.path().join("box.png")).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        assert_eq!(names.len(), 2, "no temporary files left: {names:?}");
    }
}
