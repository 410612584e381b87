//! SVG plots (plotters' SVG backend: text as SVG `<text>`, no system fonts needed): residuals per
//! pose before and after a calibration (the paper's Figure 3) and the training-set sweep (Table 6's
//! curve, the paper's points on it).

use crate::calib::PoseResidual;
#[cfg(feature = "sim")]
use crate::scenario::summary::SweepSummary;
use plotters::prelude::*;
use std::path::Path;

const BLUE_: RGBColor = RGBColor(40, 90, 200);
const RED_: RGBColor = RGBColor(210, 50, 40);
#[cfg(feature = "sim")]
const GREY_: RGBColor = RGBColor(120, 120, 120);

fn err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> crate::io::IoError + '_ {
    move |e| crate::io::IoError::new(path, format!("cannot draw the plot: {e}"))
}

/// Figure 3: each pose's distance between measured and predicted ball, with the start parameters
/// and with the calibrated ones, on a log scale (before is centimetres, after millimetres).
pub fn residuals_svg(
    path: &Path,
    title: &str,
    poses: &[PoseResidual],
) -> Result<(), crate::io::IoError> {
    let e = err(path);
    let mm: Vec<(f64, f64)> = poses
        .iter()
        .map(|p| (p.before_m * 1e3, p.after_m * 1e3))
        .collect();
    // Room above the highest point for the legend (upper right, where the last poses are).
    let hi = mm.iter().map(|m| m.0.max(m.1)).fold(1.0, f64::max) * 8.0;
    let lo = mm.iter().map(|m| m.0.min(m.1)).fold(hi, f64::min).max(0.05) / 1.5;
    let n = poses.len().max(1) as f64;
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (900, 420)).into_drawing_area();
        root.fill(&WHITE).map_err(&e)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(-0.5..n - 0.5, (lo..hi).log_scale())
            .map_err(&e)?;
        chart
            .configure_mesh()
            .x_desc("pose (in dataset order)")
            .y_desc("distance measured - predicted, mm (log)")
            .draw()
            .map_err(&e)?;
        for (which, color, pick) in [
            ("before (start parameters)", RED_, 0usize),
            ("after calibration", BLUE_, 1usize),
        ] {
            let pts: Vec<(f64, f64)> = mm
                .iter()
                .enumerate()
                .map(|(i, m)| (i as f64, if pick == 0 { m.0 } else { m.1 }.max(lo)))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), color.stroke_width(1)))
                .map_err(&e)?;
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))
                .map_err(&e)?
                .label(which)
                .legend(move |(x, y)| Circle::new((x + 8, y), 4, color.filled()));
        }
        legend(&mut chart).map_err(err::<String>(path))?;
        root.present().map_err(&e)?;
    }
    crate::io::write_atomic(path, buf.as_bytes())
}

#[cfg(feature = "sim")]
/// Table 6's curve over seeds: per training-set size the median over seeds of each seed's mean
/// held-out error, the seeds' spread as bars, the paper's values as points, the start parameters'
/// baseline as a dashed level.
pub fn sweep_svg(path: &Path, title: &str, sw: &SweepSummary) -> Result<(), crate::io::IoError> {
    let e = err(path);
    let max_n = sw.rows.iter().map(|r| r.train_size).max().unwrap_or(1) as f64;
    let top = sw
        .rows
        .iter()
        .map(|r| r.mean_error_mm.hi.max(r.paper_mm.unwrap_or(0.0)))
        .fold(sw.baseline_mean_error_mm.hi, f64::max)
        .max(sw.baseline_paper_mm.unwrap_or(0.0))
        * 1.1;
    let seeds = sw.baseline_mean_error_mm.n();
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (800, 450)).into_drawing_area();
        root.fill(&WHITE).map_err(&e)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..max_n + 2.0, 0.0..top)
            .map_err(&e)?;
        chart
            .configure_mesh()
            .x_desc("training poses")
            .y_desc("mean error on held-out poses, mm")
            .draw()
            .map_err(&e)?;
        let base = sw.baseline_mean_error_mm.median;
        chart
            .draw_series(DashedLineSeries::new(
                vec![(0.0, base), (max_n + 2.0, base)],
                6,
                4,
                GREY_.stroke_width(1),
            ))
            .map_err(&e)?
            .label(format!("start parameters (baseline {base:.1} mm)"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], GREY_));
        let mean: Vec<(f64, f64)> = sw
            .rows
            .iter()
            .map(|r| (r.train_size as f64, r.mean_error_mm.median))
            .collect();
        chart
            .draw_series(LineSeries::new(mean.clone(), BLUE_.stroke_width(2)))
            .map_err(&e)?
            .label(format!(
                "simulated: median over {seeds} seed(s), bars: {}",
                crate::scenario::summary::spread_name(seeds)
            ))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLUE_.stroke_width(2)));
        chart
            .draw_series(sw.rows.iter().map(|r| {
                let x = r.train_size as f64;
                PathElement::new(
                    vec![(x, r.mean_error_mm.lo), (x, r.mean_error_mm.hi)],
                    BLUE_.stroke_width(2),
                )
            }))
            .map_err(&e)?;
        chart
            .draw_series(mean.iter().map(|&p| Circle::new(p, 4, BLUE_.filled())))
            .map_err(&e)?;
        let mut paper: Vec<(f64, f64)> = sw
            .rows
            .iter()
            .filter_map(|r| r.paper_mm.map(|p| (r.train_size as f64, p)))
            .collect();
        if let Some(b) = sw.baseline_paper_mm {
            paper.push((0.0, b));
        }
        chart
            .draw_series(
                paper
                    .iter()
                    .map(|&p| TriangleMarker::new(p, 7, RED_.filled())),
            )
            .map_err(&e)?
            .label("paper (Table 6; baseline at 0)")
            .legend(|(x, y)| TriangleMarker::new((x + 8, y), 6, RED_.filled()));
        legend(&mut chart).map_err(err::<String>(path))?;
        root.present().map_err(&e)?;
    }
    crate::io::write_atomic(path, buf.as_bytes())
}

#[cfg(feature = "sim")]
/// The sweep's random draws against the variants named in `names` (the planned training sets):
/// the median over seeds per size, with the seeds' spread as bars.
pub fn planned_vs_random_svg(
    path: &Path,
    title: &str,
    sw: &SweepSummary,
    names: &[String],
) -> Result<(), crate::io::IoError> {
    let e = err(path);
    let series = curves(sw, "random draws (mean over draws)", names);
    let max_n = sw.rows.iter().map(|r| r.train_size).max().unwrap_or(1) as f64;
    let top = series
        .iter()
        .flat_map(|(_, rows)| rows.iter().map(|r| r.mean_error_mm.hi))
        .fold(0.0, f64::max)
        * 1.15;
    let bottom = series
        .iter()
        .flat_map(|(_, rows)| rows.iter().map(|r| r.mean_error_mm.lo))
        .fold(f64::INFINITY, f64::min)
        * 0.9;
    let colours = [BLUE_, RED_, RGBColor(40, 150, 60), RGBColor(150, 80, 170)];
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (800, 450)).into_drawing_area();
        root.fill(&WHITE).map_err(&e)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..max_n * 1.05 + 2.0, bottom.max(0.0)..top)
            .map_err(&e)?;
        chart
            .configure_mesh()
            .x_desc("training poses")
            .y_desc("mean error on held-out poses, mm")
            .draw()
            .map_err(&e)?;
        for (k, (name, rows)) in series.iter().enumerate() {
            let c = colours[k % colours.len()];
            // Offset the series a little so their bars do not hide each other.
            let dx = k as f64 * 0.4;
            draw_curve(&mut chart, rows, dx, c, name.to_string(), 4)
                .map_err(err::<String>(path))?;
        }
        legend(&mut chart).map_err(err::<String>(path))?;
        root.present().map_err(&e)?;
    }
    crate::io::write_atomic(path, buf.as_bytes())
}

#[cfg(feature = "sim")]
/// The measurement study: every curve of a sweep (its own draws and each variant named in
/// `names`) on a log axis of training poses, medians over seeds with the seeds' spread as bars,
/// each curve's band `asymptote x (1 + within)` dashed and the smallest size inside it circled.
pub fn curves_svg(
    path: &Path,
    title: &str,
    sw: &SweepSummary,
    main_name: &str,
    names: &[String],
    within: f64,
) -> Result<(), crate::io::IoError> {
    let e = err(path);
    let series = curves(sw, main_name, names);
    let max_n = sw.rows.iter().map(|r| r.train_size).max().unwrap_or(1) as f64;
    let min_n = sw
        .rows
        .iter()
        .map(|r| r.train_size)
        .min()
        .unwrap_or(1)
        .max(1) as f64;
    let top = series
        .iter()
        .flat_map(|(_, rows)| rows.iter().map(|r| r.mean_error_mm.hi))
        .fold(0.0, f64::max)
        .max(sw.baseline_mean_error_mm.median)
        * 1.15;
    let colours = [BLUE_, RED_, RGBColor(40, 150, 60), RGBColor(150, 80, 170)];
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (800, 480)).into_drawing_area();
        root.fill(&WHITE).map_err(&e)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d((min_n * 0.85..max_n * 1.15).log_scale(), 0.0..top)
            .map_err(&e)?;
        chart
            .configure_mesh()
            .x_desc("training poses (log scale)")
            .y_desc("mean error on held-out poses, mm")
            .draw()
            .map_err(&e)?;
        let base = sw.baseline_mean_error_mm.median;
        chart
            .draw_series(DashedLineSeries::new(
                vec![(min_n * 0.85, base), (max_n * 1.15, base)],
                6,
                4,
                GREY_.stroke_width(1),
            ))
            .map_err(&e)?
            .label(format!("start parameters ({base:.1} mm)"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], GREY_));
        for (k, (name, rows)) in series.iter().enumerate() {
            let c = colours[k % colours.len()];
            let knee = super::suite::knee(rows, within);
            let label = match knee {
                Some((n, ..)) => format!("{name}: within {:.0} % from {n} poses", within * 100.0),
                None => name.to_string(),
            };
            draw_curve(&mut chart, rows, 0.0, c, label, 3).map_err(err::<String>(path))?;
            if let Some((n, at, asym)) = knee {
                let band = asym * (1.0 + within);
                chart
                    .draw_series(DashedLineSeries::new(
                        vec![(min_n * 0.85, band), (max_n * 1.15, band)],
                        4,
                        4,
                        c.stroke_width(1),
                    ))
                    .map_err(&e)?;
                chart
                    .draw_series(std::iter::once(Circle::new(
                        (n as f64, at),
                        8,
                        c.stroke_width(2),
                    )))
                    .map_err(&e)?;
            }
        }
        legend(&mut chart).map_err(err::<String>(path))?;
        root.present().map_err(&e)?;
    }
    crate::io::write_atomic(path, buf.as_bytes())
}

#[cfg(feature = "sim")]
/// One curve of medians over seeds against training-set size, with the seeds' spread as bars,
/// labelled in the legend; `dx` shifts it so that neighbouring curves' bars stay apart.
fn draw_curve<'a, DB, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    rows: &[crate::scenario::summary::SweepRowSummary],
    dx: f64,
    c: RGBColor,
    label: String,
    dot: u32,
) -> Result<(), String>
where
    DB: DrawingBackend + 'a,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    let pts: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| (r.train_size as f64 + dx, r.mean_error_mm.median))
        .collect();
    chart
        .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
        .map_err(e)?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
    chart
        .draw_series(rows.iter().map(|r| {
            let x = r.train_size as f64 + dx;
            PathElement::new(
                vec![(x, r.mean_error_mm.lo), (x, r.mean_error_mm.hi)],
                c.stroke_width(1),
            )
        }))
        .map_err(e)?;
    chart
        .draw_series(pts.iter().map(|&p| Circle::new(p, dot, c.filled())))
        .map_err(e)?;
    Ok(())
}

#[cfg(feature = "sim")]
/// The sweep's own rows under `main`, then each variant named in `names`.
fn curves<'s>(
    sw: &'s SweepSummary,
    main: &'s str,
    names: &[String],
) -> Vec<(&'s str, &'s [crate::scenario::summary::SweepRowSummary])> {
    std::iter::once((main, sw.rows.as_slice()))
        .chain(
            sw.variants
                .iter()
                .filter(|(n, _)| names.contains(n))
                .map(|(n, r)| (n.as_str(), r.as_slice())),
        )
        .collect()
}

/// The legend every plot here has: upper right, on a white box with a black border.
fn legend<'a, DB, CT>(chart: &mut ChartContext<'a, DB, CT>) -> Result<(), String>
where
    DB: DrawingBackend + 'a,
    CT: CoordTranslate,
{
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .draw()
        .map_err(|x| x.to_string())
}
