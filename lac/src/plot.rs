//! `lac plot`: the evaluation curves of training runs as PNG and SVG figures and one merged CSV,
//! each run on its own line and their mean ± standard deviation as a band (the paper's reward
//! figure, Fig. 6).
//!
//! A run directory holds the `curve.csv` every trainer writes (`env_steps, updates, wall_s,
//! eval_success_rate, eval_mean_return, eval_mean_steps`, one row per evaluation). Runs are
//! aligned by evaluation: the k-th rows of every run form one point of the band, at their mean
//! step count (the trainers evaluate at the first episode end after each multiple of
//! `--eval-every`, so the k-th rows lie within one episode of each other).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::{Context, Result, anyhow, bail};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::cli::{PlotArgs, PlotMetric};

/// The sans-serif face every figure's text is set in, bundled so that a machine without fonts
/// (or without fontconfig) still draws text.
const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// One evaluation row of a `curve.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct EvalRow {
    /// Environment steps when the evaluation ran.
    pub env_steps: f64,
    /// Wall-clock seconds since the run started.
    pub wall_s: f64,
    /// Evaluation success rate, 0 to 1.
    pub success_rate: f64,
    /// Mean evaluation return.
    pub mean_return: f64,
    /// Mean evaluation episode length, high-level steps.
    pub mean_steps: f64,
}

impl EvalRow {
    /// The value `metric` plots, in its figure's unit.
    pub fn value(&self, metric: PlotMetric) -> f64 {
        match metric {
            PlotMetric::Success => 100.0 * self.success_rate,
            PlotMetric::Return => self.mean_return,
            PlotMetric::Steps => self.mean_steps,
        }
    }
}

impl PlotMetric {
    /// The y axis's label, unit included.
    fn axis(self) -> &'static str {
        match self {
            PlotMetric::Success => "evaluation success (%)",
            PlotMetric::Return => "mean evaluation return",
            PlotMetric::Steps => "mean assembly steps (high-level steps)",
        }
    }

    /// The column name in the merged CSV.
    fn column(self) -> &'static str {
        match self {
            PlotMetric::Success => "success_pct",
            PlotMetric::Return => "return",
            PlotMetric::Steps => "steps",
        }
    }
}

/// Reads `dir/curve.csv`; an error names the file and the line.
pub(crate) fn read_curve(dir: &Path) -> Result<Vec<EvalRow>> {
    let path = dir.join("curve.csv");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines().enumerate();
    let header = lines.next().map(|(_, h)| h).unwrap_or_default();
    let columns: Vec<&str> = header.split(',').collect();
    let col = |name: &str| {
        columns
            .iter()
            .position(|c| *c == name)
            .ok_or_else(|| anyhow!("{}: no column `{name}` in the header", path.display()))
    };
    let (steps, wall, success, ret, len) = (
        col("env_steps")?,
        col("wall_s")?,
        col("eval_success_rate")?,
        col("eval_mean_return")?,
        col("eval_mean_steps")?,
    );
    let mut rows = Vec::new();
    for (i, line) in lines.filter(|(_, l)| !l.trim().is_empty()) {
        let fields: Vec<&str> = line.split(',').collect();
        let field = |c: usize| -> Result<f64> {
            let raw = fields.get(c).ok_or_else(|| {
                anyhow!(
                    "{}:{}: {} fields, expected {}",
                    path.display(),
                    i + 1,
                    fields.len(),
                    columns.len()
                )
            })?;
            let v: f64 = raw.trim().parse().with_context(|| {
                format!("{}:{}: `{raw}` is not a number", path.display(), i + 1)
            })?;
            if !v.is_finite() {
                bail!("{}:{}: `{raw}` is not finite", path.display(), i + 1);
            }
            Ok(v)
        };
        rows.push(EvalRow {
            env_steps: field(steps)?,
            wall_s: field(wall)?,
            success_rate: field(success)?,
            mean_return: field(ret)?,
            mean_steps: field(len)?,
        });
    }
    if rows.is_empty() {
        bail!("{}: no evaluation rows", path.display());
    }
    Ok(rows)
}

/// One run's line.
#[derive(Debug, Clone)]
pub(crate) struct Series {
    /// The legend's label.
    pub label: String,
    /// `(x, y)` points, x increasing.
    pub points: Vec<(f64, f64)>,
}

/// A band point: mean x, mean y and the sample standard deviation of y over the runs (0 for a
/// single run).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct BandPoint {
    /// Mean x of the aligned points.
    pub x: f64,
    /// Mean y.
    pub mean: f64,
    /// Sample standard deviation of y (n - 1 in the denominator).
    pub std: f64,
}

/// The mean ± std band over `series`, aligned by index, as long as the shortest series.
pub(crate) fn band(series: &[Series]) -> Vec<BandPoint> {
    let len = series.iter().map(|s| s.points.len()).min().unwrap_or(0);
    (0..len)
        .map(|k| {
            let n = series.len() as f64;
            let x = series.iter().map(|s| s.points[k].0).sum::<f64>() / n;
            let mean = series.iter().map(|s| s.points[k].1).sum::<f64>() / n;
            let var = if series.len() > 1 {
                series
                    .iter()
                    .map(|s| (s.points[k].1 - mean).powi(2))
                    .sum::<f64>()
                    / (n - 1.0)
            } else {
                0.0
            };
            BandPoint {
                x,
                mean,
                std: var.sqrt(),
            }
        })
        .collect()
}

/// A mean line with its ± std band.
pub(crate) struct Band<'a> {
    /// The legend's label.
    pub label: &'a str,
    /// The points.
    pub points: &'a [BandPoint],
    /// Its colour: the `i`-th of the palette, or black for `None` (the mean over coloured runs).
    pub colour: Option<usize>,
}

/// How the x axis's ticks read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum XTicks {
    /// Thousands: `50k` (environment steps).
    Thousands,
    /// Whole numbers (high-level steps).
    Plain,
}

/// A line chart: a title, axis labels, the lines, and mean lines with their bands.
pub(crate) struct Chart<'a> {
    /// Caption above the plot.
    pub title: &'a str,
    /// The x axis's label, unit included.
    pub x_label: &'a str,
    /// The y axis's label, unit included.
    pub y_label: &'a str,
    /// One line each.
    pub series: &'a [Series],
    /// Mean ± std bands, drawn under the lines.
    pub bands: &'a [Band<'a>],
    /// How the x ticks read.
    pub x_ticks: XTicks,
    /// The y range; `None` fits the data.
    pub y_range: Option<(f64, f64)>,
}

/// Writes `chart` to `stem.png` (900 x 560) and `stem.svg`; the two paths.
pub(crate) fn write_chart(stem: &Path, chart: &Chart<'_>) -> Result<[PathBuf; 2]> {
    static REGISTER: Once = Once::new();
    REGISTER.call_once(|| {
        // The bundled font is a valid TrueType file; failing here would be a build defect.
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
            .unwrap_or_else(|_| panic!("the bundled DejaVu Sans does not parse"));
    });
    if let Some(dir) = stem.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    let size = (900, 560);
    draw(BitMapBackend::new(&png, size).into_drawing_area(), chart)
        .with_context(|| format!("cannot draw {}", png.display()))?;
    draw(SVGBackend::new(&svg, size).into_drawing_area(), chart)
        .with_context(|| format!("cannot draw {}", svg.display()))?;
    Ok([png, svg])
}

/// The colours of successive lines (Okabe-Ito, readable by colour-blind readers).
const PALETTE: [RGBColor; 7] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(86, 180, 233),
    RGBColor(230, 159, 0),
    RGBColor(240, 228, 66),
];

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, c: &Chart<'_>) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("{e}");
    root.fill(&WHITE).map_err(err)?;
    let band_points = c.bands.iter().flat_map(|b| b.points.iter());
    let xs = c
        .series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .chain(band_points.clone().map(|b| b.x));
    let x_max = xs.fold(0.0f64, f64::max).max(match c.x_ticks {
        XTicks::Thousands => 1.0,
        XTicks::Plain => 1.0,
    });
    let (y_min, y_max) = c.y_range.unwrap_or_else(|| {
        let ys = c
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.1))
            .chain(band_points.clone().map(|b| b.mean - b.std))
            .chain(band_points.map(|b| b.mean + b.std));
        let (lo, hi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), y| {
            (lo.min(y), hi.max(y))
        });
        let pad = 0.05 * (hi - lo).max(1.0);
        (lo - pad, hi + pad)
    });
    let mut chart = ChartBuilder::on(&root)
        .caption(c.title, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(0.0..x_max * 1.02, y_min..y_max)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(c.x_label)
        .y_desc(c.y_label)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .x_label_formatter(&|x| match c.x_ticks {
            XTicks::Thousands => format!("{:.0}k", x / 1000.0),
            XTicks::Plain => format!("{x:.0}"),
        })
        .y_label_formatter(&|y| format!("{y:.0}"))
        .light_line_style(RGBColor(240, 240, 240))
        .draw()
        .map_err(err)?;
    for b in c.bands {
        let colour = b.colour.map_or(BLACK, |i| PALETTE[i % PALETTE.len()]);
        let upper = b.points.iter().map(|p| (p.x, (p.mean + p.std).min(y_max)));
        let lower = b
            .points
            .iter()
            .rev()
            .map(|p| (p.x, (p.mean - p.std).max(y_min)));
        chart
            .draw_series(std::iter::once(Polygon::new(
                upper.chain(lower).collect::<Vec<_>>(),
                colour.mix(0.15).filled(),
            )))
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(
                b.points.iter().map(|p| (p.x, p.mean)),
                colour.stroke_width(3),
            ))
            .map_err(err)?
            .label(b.label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(3))
            });
    }
    for (i, s) in c.series.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(
                s.points.iter().copied(),
                colour.stroke_width(2),
            ))
            .map_err(err)?
            .label(&s.label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(2))
            });
        // Markers for evaluations; a dense trace is a line alone.
        if s.points.len() <= 100 {
            chart
                .draw_series(s.points.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                .map_err(err)?;
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .draw()
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

/// `lac plot`: reads every run's `curve.csv`, writes `<out>.png`, `<out>.svg` and `<out>.csv`
/// (per-run values, mean and standard deviation per evaluation), and prints their paths.
pub fn run(args: &PlotArgs) -> Result<std::process::ExitCode> {
    if args.runs.is_empty() {
        bail!("give at least one run directory (one that holds a curve.csv)");
    }
    let mut series = Vec::new();
    let mut rows = Vec::new();
    for dir in &args.runs {
        let curve = read_curve(dir)?;
        let label = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| dir.display().to_string());
        series.push(Series {
            label,
            points: curve
                .iter()
                .map(|r| (r.env_steps, r.value(args.metric)))
                .collect(),
        });
        rows.push(curve);
    }
    let band = band(&series);
    check_aligned(&series, &band)?;
    let y_range = (args.metric == PlotMetric::Success).then_some((0.0, 102.0));
    let title = args
        .title
        .clone()
        .unwrap_or_else(|| format!("{} over {} run(s)", args.metric.axis(), args.runs.len()));
    let band_label = format!("mean ± std ({} runs)", series.len());
    let mean = [Band {
        label: &band_label,
        points: &band,
        colour: None,
    }];
    let chart = Chart {
        title: &title,
        x_label: "environment steps",
        y_label: args.metric.axis(),
        series: &series,
        bands: if series.len() > 1 { &mean } else { &[] },
        x_ticks: XTicks::Thousands,
        y_range,
    };
    let [png, svg] = write_chart(&args.out, &chart)?;
    let csv = args.out.with_extension("csv");
    std::fs::write(&csv, merged_csv(&series, &band, &rows, args.metric))
        .with_context(|| format!("cannot write {}", csv.display()))?;
    for path in [&png, &svg, &csv] {
        crate::print(format_args!("wrote {}", path.display()))?;
    }
    Ok(std::process::ExitCode::SUCCESS)
}

/// Refuses runs whose k-th evaluations lie more than half an evaluation interval apart: they
/// were evaluated on different schedules and the band would mix different points of training.
pub(crate) fn check_aligned(series: &[Series], band: &[BandPoint]) -> Result<()> {
    for (k, b) in band.iter().enumerate().skip(1) {
        let half = 0.5 * (b.x - band[k - 1].x);
        for s in series {
            if (s.points[k].0 - b.x).abs() > half {
                bail!(
                    "run {}: evaluation {} at {} steps, the other runs' at about {:.0}: plot runs \
                     evaluated on the same schedule (--eval-every)",
                    s.label,
                    k + 1,
                    s.points[k].0,
                    b.x
                );
            }
        }
    }
    Ok(())
}

/// One row per evaluation index: mean steps, each run's value and wall-clock time, mean, std.
fn merged_csv(
    series: &[Series],
    band: &[BandPoint],
    rows: &[Vec<EvalRow>],
    m: PlotMetric,
) -> String {
    let mut out = String::from("env_steps_mean");
    for s in series {
        let _ = write!(out, ",{}_{},{}_wall_s", s.label, m.column(), s.label);
    }
    let _ = writeln!(out, ",mean_{0},std_{0}", m.column());
    for (k, b) in band.iter().enumerate() {
        let _ = write!(out, "{:.0}", b.x);
        for (s, r) in series.iter().zip(rows) {
            let _ = write!(out, ",{:.4},{:.1}", s.points[k].1, r[k].wall_s);
        }
        let _ = writeln!(out, ",{:.4},{:.4}", b.mean, b.std);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(label: &str, ys: &[f64]) -> Series {
        Series {
            label: label.into(),
            points: ys
                .iter()
                .enumerate()
                .map(|(i, &y)| (1000.0 * (i + 1) as f64, y))
                .collect(),
        }
    }

    #[test]
    fn the_band_is_the_mean_and_sample_std_by_evaluation_index() {
        let b = band(&[
            series("a", &[0.0, 50.0, 100.0]),
            series("b", &[100.0, 50.0]),
        ]);
        assert_eq!(b.len(), 2, "as long as the shortest run");
        assert_eq!(b[0].mean, 50.0);
        assert!((b[0].std - 50.0 * 2f64.sqrt()).abs() < 1e-12);
        assert_eq!((b[1].mean, b[1].std), (50.0, 0.0));
        assert_eq!(
            band(&[series("a", &[30.0])])[0].std,
            0.0,
            "one run: no spread"
        );
        let mut sparse = series("c", &[0.0, 50.0, 100.0]);
        for p in &mut sparse.points {
            p.0 *= 2.0;
        }
        let runs = [series("a", &[0.0, 50.0, 100.0]), sparse];
        let err = check_aligned(&runs, &band(&runs)).unwrap_err().to_string();
        assert!(err.contains("same schedule"), "{err}");
    }

    #[test]
    fn a_curve_reads_back_and_a_bad_row_names_its_line() {
        let dir = std::env::temp_dir().join(format!("lac-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("curve.csv"),
            "env_steps,updates,wall_s,eval_success_rate,eval_mean_return,eval_mean_steps\n\
             10012,5013,37.8,1.0000,179.7435,52.00\n20144,15145,195.9,0.6000,99.1126,121.10\n",
        )
        .unwrap();
        let rows = read_curve(&dir).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[1].value(PlotMetric::Success), 60.0);
        assert_eq!(rows[1].value(PlotMetric::Steps), 121.1);
        let [png, svg] = write_chart(
            &dir.join("fig"),
            &Chart {
                title: "t",
                x_label: "environment steps",
                y_label: "evaluation success (%)",
                series: &[series("a", &[0.0, 100.0])],
                bands: &[],
                x_ticks: XTicks::Thousands,
                y_range: Some((0.0, 102.0)),
            },
        )
        .unwrap();
        let png_bytes = std::fs::read(&png).unwrap();
        assert_eq!(&png_bytes[..8], b"\x89PNG\r\n\x1a\n");
        let svg_text = std::fs::read_to_string(&svg).unwrap();
        assert!(
            svg_text.contains("evaluation success (%)"),
            "axis label in the SVG"
        );
        std::fs::write(
            dir.join("curve.csv"),
            "env_steps,updates,wall_s,eval_success_rate,eval_mean_return,eval_mean_steps\n1,2,3,x,5,6\n",
        )
        .unwrap();
        let err = format!("{:#}", read_curve(&dir).unwrap_err());
        assert!(err.contains("curve.csv:2") && err.contains("`x`"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
