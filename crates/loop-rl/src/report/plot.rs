//! Learning-curve plots (SVG and PNG) with plotters. Text is drawn with a TrueType font read at run
//! time (DejaVu Sans from Debian's `fonts-dejavu-core`, which `scripts/setup.sh` installs, or the
//! file named by `LOOP_RL_FONT`); no font file is committed.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::prelude::*;

use super::metrics::read_columns;
use crate::error::{Error, Result};

/// One line of a plot: mean and spread at each x.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    pub label: String,
    pub x: Vec<f64>,
    pub mean: Vec<f64>,
    /// Half-width of the shaded band (std over seeds or over evaluation episodes).
    pub spread: Vec<f64>,
}

const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

static FONT: OnceLock<std::result::Result<(), String>> = OnceLock::new();

/// Registers the plot font once per process.
pub(crate) fn ensure_font() -> Result<()> {
    FONT.get_or_init(|| {
        let candidates: Vec<PathBuf> = std::env::var_os("LOOP_RL_FONT")
            .map(PathBuf::from)
            .into_iter()
            .chain(FONT_PATHS.iter().map(PathBuf::from))
            .collect();
        for path in &candidates {
            if let Ok(bytes) = std::fs::read(path) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                return plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
                    .map_err(|_| format!("{} is not a usable TrueType font", path.display()));
            }
        }
        Err(format!(
            "no font for plot text: install Debian's fonts-dejavu-core (scripts/setup.sh does) or set LOOP_RL_FONT to a .ttf file (looked in {})",
            candidates.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
        ))
    })
    .clone()
    .map_err(Error::Input)
}

/// Writes `<stem>.svg` and `<stem>.png` with one line (and band) per curve; returns the paths.
pub fn plot_curves(
    stem: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    curves: &[Curve],
) -> Result<Vec<PathBuf>> {
    ensure_font()?;
    let svg = stem.with_extension("svg");
    let png = stem.with_extension("png");
    draw(
        SVGBackend::new(&svg, (900, 560)).into_drawing_area(),
        title,
        x_label,
        y_label,
        curves,
    )
    .map_err(|e| Error::Input(format!("{}: {e}", svg.display())))?;
    // Drawn into memory and encoded by the png crate (plotters' own encoder pulls `image`).
    let (w, h) = (900u32, 560u32);
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    draw(
        BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area(),
        title,
        x_label,
        y_label,
        curves,
    )
    .map_err(|e| Error::Input(format!("{}: {e}", png.display())))?;
    crate::video::write_png(&png, &rgb, w, h)?;
    Ok(vec![svg, png])
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    curves: &[Curve],
) -> std::result::Result<(), Box<dyn std::error::Error + 'static>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let points = curves.iter().flat_map(|c| {
        c.x.iter()
            .zip(c.mean.iter().zip(&c.spread))
            .filter(|(x, (m, _))| x.is_finite() && m.is_finite())
            .map(|(x, (m, s))| (*x, *m, if s.is_finite() { *s } else { 0.0 }))
    });
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, m, s) in points {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(m - s);
        y1 = y1.max(m + s);
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x1 - x0 < 1e-9 {
        x1 = x0 + 1.0;
    }
    let pad = ((y1 - y0) * 0.05).max(1e-6);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(70)
        .build_cartesian_2d(x0.min(0.0)..x1, (y0 - pad)..(y1 + pad))?;
    let y_decimals = if y1 - y0 >= 10.0 { 0 } else { 3 };
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&|y| format!("{y:.y_decimals$}"))
        .label_style(("sans-serif", 14))
        .draw()?;
    for (k, c) in curves.iter().enumerate() {
        let color = Palette99::pick(k).to_rgba();
        let pts: Vec<(f64, f64, f64)> =
            c.x.iter()
                .zip(c.mean.iter().zip(&c.spread))
                .filter(|(x, (m, _))| x.is_finite() && m.is_finite())
                .map(|(x, (m, s))| (*x, *m, if s.is_finite() { *s } else { 0.0 }))
                .collect();
        if pts.iter().any(|p| p.2 > 0.0) {
            let mut band: Vec<(f64, f64)> = pts.iter().map(|p| (p.0, p.1 + p.2)).collect();
            band.extend(pts.iter().rev().map(|p| (p.0, p.1 - p.2)));
            chart.draw_series(std::iter::once(Polygon::new(band, color.mix(0.2).filled())))?;
        }
        chart
            .draw_series(LineSeries::new(
                pts.iter().map(|p| (p.0, p.1)),
                color.stroke_width(2),
            ))?
            .label(c.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
        chart.draw_series(
            pts.iter()
                .map(|p| Circle::new((p.0, p.1), 3, color.filled())),
        )?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::LowerRight)
        .draw()?;
    root.present()?;
    Ok(())
}

/// The evaluation curve of one run directory (mean ± std over evaluation episodes).
pub fn run_curve(run: &Path, label: &str) -> Result<Curve> {
    let cols = read_columns(
        &run.join("metrics.csv"),
        &["step", "eval_return", "eval_return_std"],
    )?;
    let values = |c: &[Option<f64>]| c.iter().map(|v| v.unwrap_or(f64::NAN)).collect();
    Ok(Curve {
        label: label.to_string(),
        x: values(&cols[0]),
        mean: values(&cols[1]),
        spread: values(&cols[2]),
    })
}

/// Writes `learning_curve.svg` and `.png` into a run directory.
pub fn plot_run(run: &Path, task: &str, algo: &str, seed: u64) -> Result<Vec<PathBuf>> {
    let curve = run_curve(run, &format!("{algo} (seed {seed})"))?;
    plot_curves(
        &run.join("learning_curve"),
        &format!("{task}: {algo}, evaluation return (mean ± std over episodes)"),
        "environment steps",
        "return",
        &[curve],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plots_are_written_in_both_formats() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("metrics.csv"),
            "step,eval_return,eval_return_std,wall_s,env\n1000,-1200,100,1,Pendulum-v1\n2000,-400,50,2,Pendulum-v1\n3000,-150,,3,Pendulum-v1\n",
        )
        .unwrap();
        let paths = plot_run(dir.path(), "Pendulum-v1", "sac", 0).unwrap();
        let svg = std::fs::read_to_string(&paths[0]).unwrap();
        assert!(svg.contains("<svg") && svg.contains("sac (seed 0)"));
        let png = std::fs::read(&paths[1]).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let curve = run_curve(dir.path(), "x").unwrap();
        assert_eq!(curve.x, vec![1000.0, 2000.0, 3000.0]);
        assert!(curve.spread[2].is_nan(), "an empty cell is a missing value");
    }
}
