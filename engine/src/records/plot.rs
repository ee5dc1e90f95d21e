//! Line plots as self-contained SVG text, drawn with plotters' SVG backend: the layer the
//! evaluation's figures share (the accuracy-speed frontier of `eval baseline --out`).
//!
//! Text is written as SVG `<text>` in a generic sans-serif font, so no font files are read;
//! every number comes from the caller's series.

use plotters::prelude::*;

/// One line of a plot.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// Why a plot could not be drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    #[error("nothing to plot: every series is empty or not finite")]
    Empty,
    #[error("drawing the plot failed: {0}")]
    Draw(String),
}

/// Labels of a line plot.
#[derive(Debug, Clone, PartialEq)]
pub struct LinePlot<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub width_px: u32,
    pub height_px: u32,
}

/// A qualitative palette that stays apart for colour-blind readers (Okabe and Ito).
const PALETTE: [RGBColor; 6] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(86, 180, 233),
    RGBColor(230, 159, 0),
];

/// Draws the series as lines with markers over a shared linear x and y range (y from 0).
pub fn line_plot_svg(plot: &LinePlot<'_>, series: &[Series]) -> Result<String, PlotError> {
    let finite = |&(x, y): &(f64, f64)| x.is_finite() && y.is_finite();
    let points = || series.iter().flat_map(|s| s.points.iter().filter(|p| finite(p)));
    let (mut x0, mut x1, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, 0.0_f64);
    for &(x, y) in points() {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y1 = y1.max(y);
    }
    if !(x0.is_finite() && x1.is_finite()) {
        return Err(PlotError::Empty);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let y1 = if y1 > 0.0 { y1 * 1.1 } else { 1.0 };
    let mut svg = String::new();
    {
        let root =
            SVGBackend::with_string(&mut svg, (plot.width_px, plot.height_px)).into_drawing_area();
        let draw = |e: &dyn std::fmt::Display| PlotError::Draw(e.to_string());
        root.fill(&WHITE).map_err(|e| draw(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(plot.title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(x0..x1, 0.0..y1)
            .map_err(|e| draw(&e))?;
        chart
            .configure_mesh()
            .x_desc(plot.x_label)
            .y_desc(plot.y_label)
            .draw()
            .map_err(|e| draw(&e))?;
        for (i, s) in series.iter().enumerate() {
            let colour = PALETTE[i % PALETTE.len()];
            let pts: Vec<(f64, f64)> = s.points.iter().copied().filter(finite).collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
                .map_err(|e| draw(&e))?
                .label(s.label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
                });
            chart
                .draw_series(pts.into_iter().map(|p| Circle::new(p, 3, colour.filled())))
                .map_err(|e| draw(&e))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| draw(&e))?;
        root.present().map_err(|e| draw(&e))?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plot() -> LinePlot<'static> {
        LinePlot {
            title: "t",
            x_label: "budget s",
            y_label: "MAE g",
            width_px: 640,
            height_px: 400,
        }
    }

    #[test]
    fn draws_every_series_with_its_label() {
        let series = [
            Series { label: "pd liquids".into(), points: vec![(5.0, 3.0), (15.0, 0.5)] },
            Series { label: "teleop liquids".into(), points: vec![(5.0, 2.0), (15.0, 0.3)] },
        ];
        let svg = line_plot_svg(&plot(), &series).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..40.min(svg.len())]);
        assert!(svg.contains("pd liquids") && svg.contains("teleop liquids"));
        assert!(svg.contains("budget s") && svg.contains("MAE g"));
        // Each series' line and legend mark in its own colour (plotters writes hex).
        for colour in ["#0072B2", "#D55E00"] {
            assert!(svg.matches(colour).count() >= 2, "{colour} missing");
        }
    }

    #[test]
    fn nothing_finite_is_an_error_not_a_blank_picture() {
        let series = [Series { label: "x".into(), points: vec![(f64::NAN, 1.0)] }];
        assert_eq!(line_plot_svg(&plot(), &series), Err(PlotError::Empty));
        assert_eq!(line_plot_svg(&plot(), &[]), Err(PlotError::Empty));
    }
}
