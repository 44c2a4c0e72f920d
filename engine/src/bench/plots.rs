//! The bench plots, each written as SVG and PNG with `plotters` (no system fonts: text is drawn
//! with a subset of DejaVu Sans bundled in `bench/fonts/`, through `ab_glyph`, so that the plots
//! work headless and on a bare CI machine).
//!
//! - `time_vs_error`: one panel per scene; each non-reference case that rendered is a point at
//!   (time, PSNR against the reference), coloured by lens-sample count and shading (cases with
//!   every surface diffuse are measured against the diffuse reference, so they form a group of
//!   their own); each group's Pareto front (no other point both faster and more accurate) is
//!   drawn as a staircase, and each reference case's time as a dashed vertical line.
//! - `pass_times`: one horizontal bar per headline case, stacked by pass (GPU time medians): the
//!   paper's Table 2 as a picture.
//! - `time_vs_triangles`: time of each headline setting against the scene's triangle count.
//!
//! Time is the median GPU time (the sum of the passes) where the device has timestamps, else
//! the median wall-clock time.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::report::{CaseReport, Report};
use crate::error::{Error, Result};

static FONT: &[u8] = include_bytes!("fonts/DejaVuSans-subset.ttf");
static REGISTER: Once = Once::new();

fn register_font() {
    REGISTER.call_once(|| {
        // The subset is checked by the tests; a failure here would only lose the text.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

type PlotResult = std::result::Result<(), Box<dyn std::error::Error>>;

/// A colour per index, distinct for the first twenty (Tableau 10, then its lighter tones).
fn colour(i: usize) -> RGBColor {
    const C: [RGBColor; 20] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
        RGBColor(174, 199, 232),
        RGBColor(255, 187, 120),
        RGBColor(152, 223, 138),
        RGBColor(255, 152, 150),
        RGBColor(197, 176, 213),
        RGBColor(196, 156, 148),
        RGBColor(247, 182, 210),
        RGBColor(199, 199, 199),
        RGBColor(219, 219, 141),
        RGBColor(158, 218, 229),
    ];
    C[i % C.len()]
}

/// Axis tick text: no decimals once the step is large enough to need none.
fn tick(v: f64, range: f64) -> String {
    if range >= 20.0 {
        format!("{v:.0}")
    } else if range >= 2.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.3}")
    }
}

fn font(size: u32) -> TextStyle<'static> {
    ("sans-serif", size).into_font().color(&BLACK)
}

/// The Pareto front of (time, quality) points: ascending time, each strictly better than every
/// faster one.
pub fn pareto_front(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut p: Vec<(f64, f64)> = points.iter().copied().filter(|(t, q)| t.is_finite() && q.is_finite()).collect();
    p.sort_by(|a, b| a.0.total_cmp(&b.0).then(b.1.total_cmp(&a.1)));
    let mut front: Vec<(f64, f64)> = Vec::new();
    for q in p {
        let better = match front.last() {
            None => true,
            Some(l) => q.1 > l.1,
        };
        if better {
            front.push(q);
        }
    }
    front
}

fn short_label(label: &str) -> String {
    match label.strip_prefix("layered") {
        Some("") => "default".into(),
        Some(rest) => rest.trim().to_string(),
        None => label.to_string(),
    }
}

fn scene_names(report: &Report) -> Vec<String> {
    let mut v: Vec<String> = Vec::new();
    for c in &report.cases {
        if !v.contains(&c.scene) {
            v.push(c.scene.clone());
        }
    }
    v
}

fn time_vs_error<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, report: &Report) -> PlotResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let scenes = scene_names(report);
    let cols = scenes.len().clamp(1, 2);
    let rows = scenes.len().div_ceil(cols).max(1);
    let title = format!("Time against error: {} ({})", report.device.name, report.suite);
    let body = root.titled(&title, font(22))?;
    let (legend, body) = body.split_vertically(26);
    let panels = body.split_evenly((rows, cols));
    // One colour per (lens samples, shading) group: a case with every surface diffuse is measured
    // against the diffuse reference, so it gets a front of its own.
    let mut groups: Vec<(u32, bool)> = report.cases.iter().filter(|c| c.tracer != "reference").map(|c| (c.lens_samples, c.all_diffuse)).collect();
    groups.sort();
    groups.dedup();
    let group_name = |g: &(u32, bool)| format!("{} spp{}", g.0, if g.1 { ", all diffuse" } else { "" });
    // One legend for all panels, in a row under the title.
    let mut x = 60;
    for (gi, g) in groups.iter().enumerate() {
        let col = colour(gi);
        legend.draw(&Circle::new((x, 12), 4, col.filled()))?;
        legend.draw(&PathElement::new([(x - 10, 12), (x + 10, 12)], col.mix(0.7).stroke_width(2)))?;
        let text = group_name(g);
        legend.draw(&Text::new(text.clone(), (x + 16, 5), font(13)))?;
        x += 16 + 8 * text.len() as i32 + 30;
    }
    legend.draw(&Text::new("(points: settings; line: Pareto front; dashed: reference tracer)", (x, 5), font(13)))?;
    for (scene, area) in scenes.iter().zip(panels.iter()) {
        let cases: Vec<&CaseReport> = report.cases.iter().filter(|c| &c.scene == scene && c.ok()).collect();
        let mut pts: Vec<(f64, f64, &CaseReport)> = cases
            .iter()
            .filter_map(|c| Some((c.time_ms()?, c.error.as_ref()?.psnr?, *c)))
            .filter(|(t, p, _)| t.is_finite() && p.is_finite())
            .collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let refs: Vec<(f64, &CaseReport)> = cases.iter().filter(|c| c.tracer == "reference").filter_map(|c| Some((c.time_ms()?, *c))).collect();
        let tmax = pts.iter().map(|p| p.0).chain(refs.iter().map(|r| r.0)).fold(0.0f64, f64::max).max(1e-3) * 1.15;
        let (pmin, pmax) = if pts.is_empty() {
            (0.0, 60.0)
        } else {
            let lo = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
            let hi = pts.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
            ((lo - 3.0).floor(), (hi + 4.0).ceil())
        };
        let mut chart = ChartBuilder::on(area)
            .caption(scene, font(18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0f64..tmax, pmin..pmax)?;
        let xfmt = |v: &f64| tick(*v, tmax);
        let yfmt = |v: &f64| tick(*v, pmax - pmin);
        chart
            .configure_mesh()
            .x_desc("time (ms)")
            .y_desc("PSNR against the reference (dB)")
            .x_label_formatter(&xfmt)
            .y_label_formatter(&yfmt)
            .label_style(font(13))
            .axis_desc_style(font(14))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        for (i, (t, c)) in refs.iter().enumerate() {
            let col = RGBColor(90, 90, 90);
            chart.draw_series(DashedLineSeries::new([(*t, pmin), (*t, pmax)], 6, 4, col.stroke_width(1)))?;
            let text = format!("reference {} spp{}", c.lens_samples, if c.all_diffuse { ", diffuse" } else { "" });
            let y = pmax - (pmax - pmin) * (0.02 + 0.05 * i as f64);
            // Right of the line, or left of it in the right half, so that it stays in the panel.
            let style = if *t > 0.5 * tmax { font(11).pos(Pos::new(HPos::Right, VPos::Top)) } else { font(11) };
            chart.draw_series(std::iter::once(Text::new(format!(" {text} "), (*t, y), style)))?;
        }
        if pts.is_empty() {
            chart.draw_series(std::iter::once(Text::new("no image-space result (layered cases skipped)", (tmax * 0.05, (pmin + pmax) * 0.5), font(14))))?;
            continue;
        }
        for (gi, g) in groups.iter().enumerate() {
            let mine: Vec<&(f64, f64, &CaseReport)> = pts.iter().filter(|p| (p.2.lens_samples, p.2.all_diffuse) == *g).collect();
            if mine.is_empty() {
                continue;
            }
            let col = colour(gi);
            let front = pareto_front(&mine.iter().map(|p| (p.0, p.1)).collect::<Vec<_>>());
            let mut stairs = Vec::new();
            for (i, p) in front.iter().enumerate() {
                stairs.push(*p);
                stairs.push((front.get(i + 1).map_or(tmax, |n| n.0), p.1));
            }
            chart.draw_series(LineSeries::new(stairs, col.mix(0.7).stroke_width(2)))?;
            chart.draw_series(mine.iter().enumerate().map(|(i, (t, p, c))| {
                // Alternate the label above and below the point: neighbours in time overlap less.
                let dy = if i % 2 == 0 { -14 } else { 4 };
                EmptyElement::at((*t, *p)) + Circle::new((0, 0), 4, col.filled()) + Text::new(short_label(&c.label), (6, dy), font(11))
            }))?;
        }
    }
    root.present()?;
    Ok(())
}

fn headline(report: &Report) -> Vec<&CaseReport> {
    report.cases.iter().filter(|c| c.ok() && c.headline && c.time_ms().is_some()).collect()
}

fn pass_times<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, report: &Report) -> PlotResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let bars = headline(report);
    let names = report.pass_names();
    let labels: Vec<String> = bars.iter().map(|c| format!("{}: {} ({} spp)", c.scene, c.label, c.lens_samples)).collect();
    let n = bars.len().max(1);
    // The suite's first case at the top: bar i sits in segment n - 1 - i.
    let slot = |i: usize| n - 1 - i;
    let tmax = bars.iter().map(|c| c.passes.iter().map(|p| p.median_ms).sum::<f64>().max(c.time_ms().unwrap_or(0.0))).fold(0.0, f64::max).max(1e-3) * 1.15;
    let title = format!("GPU time per pass: {} ({})", report.device.name, report.suite);
    let body = root.titled(&title, font(20))?;
    let legend_w = 250;
    let (plot, legend) = body.split_horizontally(body.dim_in_pixel().0.saturating_sub(legend_w));
    let label_w = labels.iter().map(|l| l.len()).max().unwrap_or(10) as u32 * 7 + 16;
    let mut chart = ChartBuilder::on(&plot)
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(label_w.min(420))
        // An integer range is inclusive in plotters: n - 1 gives n segments.
        .build_cartesian_2d(0f64..tmax, (0..n - 1).into_segmented())?;
    let fmt = |v: &SegmentValue<usize>| match v {
        SegmentValue::CenterOf(i) if *i < n => labels.get(n - 1 - *i).cloned().unwrap_or_default(),
        _ => String::new(),
    };
    let xfmt = |v: &f64| tick(*v, tmax);
    chart
        .configure_mesh()
        .disable_y_mesh()
        .y_labels(n)
        .y_label_formatter(&fmt)
        .x_label_formatter(&xfmt)
        .x_desc("median GPU time (ms)")
        .label_style(font(13))
        .axis_desc_style(font(14))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    if bars.is_empty() {
        chart.draw_series(std::iter::once(Text::new("no case rendered", (tmax * 0.05, SegmentValue::CenterOf(0)), font(14))))?;
    }
    let mut drawn = Vec::new();
    for (pi, name) in names.iter().enumerate() {
        let col = colour(pi);
        let mut rects = Vec::new();
        for (bi, c) in bars.iter().enumerate() {
            let Some(p) = c.passes.iter().find(|p| &p.name == name) else { continue };
            let start: f64 = c.passes.iter().take_while(|q| &q.name != name).map(|q| q.median_ms).sum();
            let mut r = Rectangle::new([(start, SegmentValue::Exact(slot(bi))), (start + p.median_ms, SegmentValue::Exact(slot(bi) + 1))], col.filled());
            r.set_margin(4, 4, 0, 0);
            rects.push(r);
        }
        if !rects.is_empty() {
            chart.draw_series(rects)?;
            drawn.push((name.clone(), col));
        }
    }
    chart.draw_series(bars.iter().enumerate().map(|(bi, c)| {
        let total: f64 = c.passes.iter().map(|p| p.median_ms).sum();
        Text::new(format!("{total:.1} ms"), (total + tmax * 0.01, SegmentValue::CenterOf(slot(bi))), font(12).pos(Pos::new(HPos::Left, VPos::Center)))
    }))?;
    // The legend beside the plot, in the passes' order (the order of the frame).
    legend.draw(&Text::new("passes", (10, 14), font(14)))?;
    for (i, (name, col)) in drawn.iter().enumerate() {
        let y = 40 + 20 * i as i32;
        legend.draw(&Rectangle::new([(10, y - 6), (24, y + 6)], col.filled()))?;
        legend.draw(&Text::new(name.clone(), (32, y - 7), font(13)))?;
    }
    root.present()?;
    Ok(())
}

fn time_vs_triangles<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, report: &Report) -> PlotResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let cases: Vec<&CaseReport> = headline(report).into_iter().filter(|c| c.triangles.is_some()).collect();
    // (legend name, points (triangles, time, scene)) per headline setting.
    type Series = (String, Vec<(f64, f64, String)>);
    let mut series: Vec<Series> = Vec::new();
    for c in &cases {
        let key = format!("{} ({} spp, {}x{})", c.label, c.lens_samples, c.width, c.height);
        let p = (c.triangles.unwrap_or(0) as f64, c.time_ms().unwrap_or(0.0), c.scene.clone());
        match series.iter_mut().find(|s| s.0 == key) {
            Some(s) => s.1.push(p),
            None => series.push((key, vec![p])),
        }
    }
    let xmax = cases.iter().filter_map(|c| c.triangles).max().unwrap_or(1) as f64 * 1.15;
    let ymax = cases.iter().filter_map(|c| c.time_ms()).fold(0.0, f64::max).max(1e-3) * 1.15;
    let title = format!("Time against triangle count: {} ({})", report.device.name, report.suite);
    let mut chart = ChartBuilder::on(root)
        .caption(title, font(20))
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..xmax, 0f64..ymax)?;
    chart
        .configure_mesh()
        .x_desc("triangles")
        .y_desc("time (ms)")
        .x_label_formatter(&|v| format!("{:.0}k", v / 1000.0))
        .y_label_formatter(&|v| tick(*v, ymax))
        .label_style(font(13))
        .axis_desc_style(font(14))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    if series.is_empty() {
        chart.draw_series(std::iter::once(Text::new("no case rendered", (xmax * 0.05, ymax * 0.5), font(14))))?;
    }
    for (si, (name, pts)) in series.iter_mut().enumerate() {
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let col = colour(si);
        chart
            .draw_series(LineSeries::new(pts.iter().map(|p| (p.0, p.1)), col.stroke_width(2)))?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], col.stroke_width(2)));
        chart.draw_series(pts.iter().map(|(x, y, s)| EmptyElement::at((*x, *y)) + Circle::new((0, 0), 4, col.filled()) + Text::new(s.clone(), (6, -12), font(11))))?;
    }
    chart.configure_series_labels().position(SeriesLabelPosition::UpperLeft).label_font(font(12)).background_style(WHITE.mix(0.85)).border_style(BLACK).draw()?;
    root.present()?;
    Ok(())
}

fn plot_err(path: &Path, e: Box<dyn std::error::Error>) -> Error {
    Error::Output { path: path.display().to_string(), message: format!("plot: {e}") }
}

/// Draws `$draw` into `<dir>/<stem>.svg` and `<dir>/<stem>.png`, pushing both paths on `$out`.
macro_rules! write_both {
    ($out:expr, $dir:expr, $stem:expr, $size:expr, $report:expr, $draw:ident) => {{
        let size: (u32, u32) = $size;
        let svg_path = $dir.join(format!("{}.svg", $stem));
        {
            let root = SVGBackend::new(&svg_path, size).into_drawing_area();
            $draw(&root, $report).map_err(|e| plot_err(&svg_path, e))?;
        }
        let png_path = $dir.join(format!("{}.png", $stem));
        let mut buf = vec![0u8; size.0 as usize * size.1 as usize * 3];
        {
            let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
            $draw(&root, $report).map_err(|e| plot_err(&png_path, e))?;
        }
        crate::image_io::write_png_rgb8(&png_path, size.0, size.1, &buf)?;
        $out.push(svg_path);
        $out.push(png_path);
    }};
}

/// Writes the three plots as SVG and PNG into `dir`; returns their paths.
pub fn write_all(report: &Report, dir: &Path) -> Result<Vec<PathBuf>> {
    register_font();
    std::fs::create_dir_all(dir).map_err(|e| Error::Output { path: dir.display().to_string(), message: e.to_string() })?;
    let scenes = scene_names(report).len().max(1);
    let cols = scenes.clamp(1, 2) as u32;
    let rows = scenes.div_ceil(cols as usize) as u32;
    let bars = headline(report).len().max(1) as u32;
    let mut out = Vec::new();
    write_both!(out, dir, "time_vs_error", (600 * cols, 90 + 420 * rows), report, time_vs_error);
    let passes = report.pass_names().len() as u32;
    write_both!(out, dir, "pass_times", (1200, (130 + 44 * bars).max(100 + 20 * passes)), report, pass_times);
    write_both!(out, dir, "time_vs_triangles", (900, 560), report, time_vs_triangles);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pareto_keeps_only_undominated_points() {
        let f = pareto_front(&[(3.0, 30.0), (1.0, 20.0), (2.0, 18.0), (4.0, 29.0), (5.0, 35.0), (1.0, 19.0)]);
        assert_eq!(f, vec![(1.0, 20.0), (3.0, 30.0), (5.0, 35.0)]);
        assert!(pareto_front(&[(f64::NAN, 1.0)]).is_empty());
    }

    #[test]
    fn bundled_font_parses_and_measures_text() {
        register_font();
        let (w, h) = ("sans-serif", 20).into_font().box_size("PSNR (dB) 123").expect("font registered");
        assert!(w > 50 && h > 5, "{w} x {h}");
    }

    #[test]
    fn short_labels() {
        assert_eq!(short_label("layered"), "default");
        assert_eq!(short_label("layered sectors=1"), "sectors=1");
        assert_eq!(short_label("reference"), "reference");
    }
}
