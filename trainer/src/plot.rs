//! PNG plots, drawn with plotters. Text is set in DejaVu Sans embedded in
//! the binary, so that no system font is looked up (nor needed).

use anyhow::{anyhow, Result};
use plotters::prelude::*;
use plotters::style::FontStyle;
use std::path::Path;

/// A named series of (x, y) points.
#[derive(Debug, Clone)]
pub struct Line {
    /// Legend entry.
    pub label: String,
    /// Points in x order.
    pub points: Vec<(f64, f64)>,
}

/// A horizontal reference line.
#[derive(Debug, Clone)]
pub struct Level {
    /// Legend entry.
    pub label: String,
    /// Its height.
    pub y: f64,
}

const FONT: &str = "sans-serif";
const SIZE: (u32, u32) = (900, 560);
/// Title size: a title of about 100 characters fits the width.
const TITLE: u32 = 17;

fn register_font() -> Result<()> {
    static ONCE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *ONCE.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok()
    });
    ok.then_some(())
        .ok_or_else(|| anyhow!("the embedded font did not load"))
}

fn color(k: usize) -> RGBColor {
    let (r, g, b) = Palette99::pick(k).to_rgba().rgb();
    RGBColor(r, g, b)
}

/// Success (%) against N, N on a log2 axis: a line with points per entry of
/// `lines` (x = N), and each level as a dashed horizontal line.
pub fn success_against_n(path: &Path, title: &str, lines: &[Line], levels: &[Level]) -> Result<()> {
    register_font()?;
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let xs = lines
        .iter()
        .flat_map(|l| l.points.iter().map(|p| p.0.log2()));
    let (lo, hi) = xs.fold((0.0f64, 1.0f64), |(lo, hi), x| (lo.min(x), hi.max(x)));
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FONT, TITLE))
        .margin(16)
        .x_label_area_size(44)
        .y_label_area_size(56)
        .build_cartesian_2d(lo - 0.2..hi + 0.2, 0.0..100.0)
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("N (candidates per decision)")
        .y_desc("success (%)")
        .x_labels((hi - lo) as usize + 1)
        .x_label_formatter(&|x| format!("{}", 2f64.powf(x.round())))
        .label_style((FONT, 15))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    for (k, l) in lines.iter().enumerate() {
        let c = color(k);
        let pts: Vec<(f64, f64)> = l.points.iter().map(|&(n, y)| (n.log2(), y)).collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
            .map_err(|e| anyhow!("{e}"))?
            .label(&l.label)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
        chart
            .draw_series(pts.into_iter().map(|p| Circle::new(p, 4, c.filled())))
            .map_err(|e| anyhow!("{e}"))?;
    }
    for (k, level) in levels.iter().enumerate() {
        let c = color(lines.len() + k);
        let dash = DashedLineSeries::new(
            [(lo - 0.2, level.y), (hi + 0.2, level.y)],
            8,
            6,
            c.stroke_width(2),
        );
        chart
            .draw_series(dash)
            .map_err(|e| anyhow!("{e}"))?
            .label(&level.label)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    // The legend goes in the half of the plot where the data is not.
    let ys: Vec<f64> = lines
        .iter()
        .flat_map(|l| l.points.iter().map(|p| p.1))
        .chain(levels.iter().map(|l| l.y))
        .collect();
    let mean_y = ys.iter().sum::<f64>() / ys.len().max(1) as f64;
    let corner = if mean_y >= 50.0 {
        SeriesLabelPosition::LowerRight
    } else {
        SeriesLabelPosition::UpperRight
    };
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 15))
        .position(corner)
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow!("{e}"))
}

/// One panel per entry of `panels`, side by side: its lines (x = step,
/// y = loss), each panel scaled to its own values.
pub fn curves(path: &Path, title: &str, panels: &[(String, Vec<Line>)]) -> Result<()> {
    register_font()?;
    let width = 360 * panels.len().max(1) as u32;
    let root = BitMapBackend::new(path, (width, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let root = root
        .titled(title, (FONT, TITLE))
        .map_err(|e| anyhow!("{e}"))?;
    for (area, (name, lines)) in root
        .split_evenly((1, panels.len().max(1)))
        .iter()
        .zip(panels)
    {
        let pts = lines.iter().flat_map(|l| l.points.iter());
        let (x_hi, y_lo, y_hi) = pts.fold(
            (1.0f64, f64::INFINITY, f64::NEG_INFINITY),
            |(x, lo, hi), p| (x.max(p.0), lo.min(p.1), hi.max(p.1)),
        );
        let (y_lo, y_hi) = if y_lo.is_finite() {
            (y_lo, y_hi.max(y_lo + 1e-6))
        } else {
            (0.0, 1.0)
        };
        let mut chart = ChartBuilder::on(area)
            .caption(name, (FONT, 17))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..x_hi, y_lo..y_hi)
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_desc("step")
            .x_labels(4)
            .y_labels(6)
            .label_style((FONT, 13))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        for (k, l) in lines.iter().enumerate() {
            let c = color(k);
            chart
                .draw_series(LineSeries::new(l.points.clone(), c.stroke_width(1)))
                .map_err(|e| anyhow!("{e}"))?
                .label(&l.label)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], c.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .label_font((FONT, 13))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
    }
    root.present().map_err(|e| anyhow!("{e}"))
}

/// One panel of [`support`]: an anchor's region and each policy's actions
/// projected on its plane, each with its legend entry.
pub struct SupportPanel<'a> {
    /// Panel caption.
    pub title: String,
    /// The anchor's BC95 region.
    pub region: &'a crate::support::region::Region,
    /// Legend entry and projected actions, per policy.
    pub clouds: Vec<(String, Vec<[f64; 2]>)>,
}

/// Grid cells per side on which the BC95 boundary is traced.
const CONTOUR_GRID: usize = 120;

/// The support diagnostic's figure: a panel per anchor, its BC reference
/// actions in grey, the BC95 boundary in black (the grid cells inside it
/// with a neighbour outside), and each policy's actions in its colour.
pub fn support(path: &Path, title: &str, panels: &[SupportPanel]) -> Result<()> {
    register_font()?;
    let cols = panels.len().clamp(1, 4);
    let rows = panels.len().div_ceil(cols).max(1);
    let root =
        BitMapBackend::new(path, (340 * cols as u32, 340 * rows as u32 + 30)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let root = root
        .titled(title, (FONT, TITLE))
        .map_err(|e| anyhow!("{e}"))?;
    for (area, p) in root.split_evenly((rows, cols)).iter().zip(panels) {
        let all = p
            .region
            .points()
            .iter()
            .chain(p.clouds.iter().flat_map(|(_, c)| c.iter()));
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for q in all {
            for d in 0..2 {
                lo[d] = lo[d].min(q[d]);
                hi[d] = hi[d].max(q[d]);
            }
        }
        for d in 0..2 {
            let pad = 0.05 * (hi[d] - lo[d]).max(1e-3);
            (lo[d], hi[d]) = (lo[d] - pad, hi[d] + pad);
        }
        let mut chart = ChartBuilder::on(area)
            .caption(&p.title, (FONT, 15))
            .margin(8)
            .x_label_area_size(24)
            .y_label_area_size(36)
            .build_cartesian_2d(lo[0]..hi[0], lo[1]..hi[1])
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_labels(4)
            .y_labels(4)
            .label_style((FONT, 11))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        let grey = RGBColor(190, 190, 190);
        chart
            .draw_series(
                p.region
                    .points()
                    .iter()
                    .map(|q| Circle::new((q[0], q[1]), 1, grey.filled())),
            )
            .map_err(|e| anyhow!("{e}"))?;
        let step = [
            (hi[0] - lo[0]) / CONTOUR_GRID as f64,
            (hi[1] - lo[1]) / CONTOUR_GRID as f64,
        ];
        let inside: Vec<Vec<bool>> = (0..CONTOUR_GRID)
            .map(|i| {
                (0..CONTOUR_GRID)
                    .map(|j| {
                        let x = [
                            lo[0] + (i as f64 + 0.5) * step[0],
                            lo[1] + (j as f64 + 0.5) * step[1],
                        ];
                        p.region.score_at(x) <= p.region.threshold
                    })
                    .collect()
            })
            .collect();
        let edge = |i: usize, j: usize| {
            inside[i][j]
                && [(0, 1), (2, 1), (1, 0), (1, 2)].iter().any(|&(di, dj)| {
                    let (a, b) = ((i + di).checked_sub(1), (j + dj).checked_sub(1));
                    match (a, b) {
                        (Some(a), Some(b)) if a < CONTOUR_GRID && b < CONTOUR_GRID => !inside[a][b],
                        _ => true,
                    }
                })
        };
        let boundary: Vec<(f64, f64)> = (0..CONTOUR_GRID)
            .flat_map(|i| (0..CONTOUR_GRID).map(move |j| (i, j)))
            .filter(|&(i, j)| edge(i, j))
            .map(|(i, j)| {
                (
                    lo[0] + (i as f64 + 0.5) * step[0],
                    lo[1] + (j as f64 + 0.5) * step[1],
                )
            })
            .collect();
        chart
            .draw_series(
                boundary
                    .into_iter()
                    .map(|q| Circle::new(q, 1, BLACK.filled())),
            )
            .map_err(|e| anyhow!("{e}"))?
            .label("BC95")
            .legend(|(x, y)| Circle::new((x + 8, y), 3, BLACK.filled()));
        for (k, (label, cloud)) in p.clouds.iter().enumerate() {
            let c = color(k);
            chart
                .draw_series(
                    cloud
                        .iter()
                        .map(|q| Circle::new((q[0], q[1]), 2, c.filled())),
                )
                .map_err(|e| anyhow!("{e}"))?
                .label(label)
                .legend(move |(x, y)| Circle::new((x + 8, y), 3, c.filled()));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.6))
            .label_font((FONT, 11))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
    }
    root.present().map_err(|e| anyhow!("{e}"))
}
