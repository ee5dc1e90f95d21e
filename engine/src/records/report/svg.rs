//! A minimal line-plot writer producing inline SVG: axes with 1-2-5 ticks, polylines,
//! horizontal reference lines and a shaded band.
//!
//! Written by hand rather than with a plotting crate: the report needs two kinds of plot,
//! the output must be small, deterministic and free of fonts or external assets, and the
//! code here is shorter than the glue a general crate would need.

use std::fmt::Write;

/// One polyline.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub label: String,
    /// CSS class, also the colour (see the report's stylesheet).
    pub class: &'static str,
    pub points: Vec<(f64, f64)>,
}

/// A horizontal line across the plot at `y`.
#[derive(Debug, Clone, PartialEq)]
pub struct HLine {
    pub label: String,
    pub class: &'static str,
    pub y: f64,
}

/// A line plot.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Plot {
    pub title: String,
    /// CSS class of the `<svg>`, naming what it plots.
    pub class: &'static str,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    pub hlines: Vec<HLine>,
    /// A shaded band between two y values (the tolerance band).
    pub band: Option<(f64, f64)>,
    /// Vertical markers at x values (resumes).
    pub vlines: Vec<f64>,
}

const WIDTH: f64 = 640.0;
const HEIGHT: f64 = 260.0;
const LEFT: f64 = 60.0;
const RIGHT: f64 = 16.0;
const TOP: f64 = 28.0;
const BOTTOM: f64 = 42.0;

/// Escapes text for HTML and SVG content and attributes.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// Tick positions at a 1, 2 or 5 times a power of ten step covering `lo..=hi`.
pub fn nice_ticks(lo: f64, hi: f64, max_ticks: usize) -> Vec<f64> {
    let span = hi - lo;
    if !span.is_finite() || span <= 0.0 || max_ticks < 2 {
        return vec![lo];
    }
    let raw = span / (max_ticks - 1) as f64;
    let exponent = raw.log10().floor() as i32;
    let magnitude = 10f64.powi(exponent);
    let mantissa = [1.0, 2.0, 5.0, 10.0].into_iter().find(|m| m * magnitude >= raw).unwrap_or(10.0);
    let step = mantissa * magnitude;
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    // Dividing by a power of ten (rather than multiplying by 0.1) keeps 0.3 exactly 0.3.
    let value = |i: i64| {
        if exponent < 0 {
            i as f64 * mantissa / 10f64.powi(-exponent)
        } else {
            i as f64 * step
        }
    };
    (first..=last).map(value).collect()
}

fn tick_label(v: f64) -> String {
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

fn extent(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.filter(|v| v.is_finite()).fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// Widens a degenerate or tight range so that lines do not sit on the frame.
fn pad(lo: f64, hi: f64) -> (f64, f64) {
    if hi - lo < 1e-9 {
        (lo - 1.0, hi + 1.0)
    } else {
        let margin = (hi - lo) * 0.05;
        (lo - margin, hi + margin)
    }
}

impl Plot {
    /// The plot as an `<svg>` element.
    pub fn to_svg(&self) -> String {
        let xs = self.series.iter().flat_map(|s| s.points.iter().map(|p| p.0));
        let (x0, x1) = extent(xs.chain(self.vlines.iter().copied())).unwrap_or((0.0, 1.0));
        let (x0, x1) = if x1 - x0 < 1e-9 { (x0, x0 + 1.0) } else { (x0, x1) };
        let ys = self.series.iter().flat_map(|s| s.points.iter().map(|p| p.1));
        let band = self.band.iter().flat_map(|&(a, b)| [a, b]);
        let (y0, y1) = extent(ys.chain(self.hlines.iter().map(|h| h.y)).chain(band))
            .map_or((0.0, 1.0), |(lo, hi)| pad(lo, hi));
        let plot_w = WIDTH - LEFT - RIGHT;
        let plot_h = HEIGHT - TOP - BOTTOM;
        let sx = |x: f64| LEFT + (x - x0) / (x1 - x0) * plot_w;
        let sy = |y: f64| TOP + (y1 - y) / (y1 - y0) * plot_h;

        let mut s = String::new();
        let _ = write!(
            s,
            r#"<svg class="plot {}" xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{HEIGHT}" viewBox="0 0 {WIDTH} {HEIGHT}" role="img" aria-label="{}">"#,
            self.class,
            escape(&self.title)
        );
        let _ =
            write!(s, r#"<text class="title" x="{LEFT}" y="18">{}</text>"#, escape(&self.title));
        let _ = write!(
            s,
            r#"<rect class="frame" x="{LEFT}" y="{TOP}" width="{plot_w}" height="{plot_h}"/>"#
        );
        if let Some((a, b)) = self.band {
            let (top, bottom) = (sy(a.max(b)), sy(a.min(b)));
            let _ = write!(
                s,
                r#"<rect class="band" x="{LEFT}" y="{top:.2}" width="{plot_w}" height="{:.2}"><title>tolerance band</title></rect>"#,
                (bottom - top).max(0.5)
            );
        }
        for x in nice_ticks(x0, x1, 8) {
            let px = sx(x);
            let _ = write!(
                s,
                r#"<line class="grid" x1="{px:.2}" y1="{TOP}" x2="{px:.2}" y2="{:.2}"/><text class="tick" x="{px:.2}" y="{:.2}" text-anchor="middle">{}</text>"#,
                TOP + plot_h,
                TOP + plot_h + 14.0,
                tick_label(x)
            );
        }
        for y in nice_ticks(y0, y1, 6) {
            let py = sy(y);
            let _ = write!(
                s,
                r#"<line class="grid" x1="{LEFT}" y1="{py:.2}" x2="{:.2}" y2="{py:.2}"/><text class="tick" x="{:.2}" y="{:.2}" text-anchor="end">{}</text>"#,
                LEFT + plot_w,
                LEFT - 6.0,
                py + 4.0,
                tick_label(y)
            );
        }
        for h in &self.hlines {
            let py = sy(h.y);
            let _ = write!(
                s,
                r#"<line class="{}" x1="{LEFT}" y1="{py:.2}" x2="{:.2}" y2="{py:.2}"><title>{}</title></line>"#,
                h.class,
                LEFT + plot_w,
                escape(&h.label)
            );
        }
        for &x in &self.vlines {
            let px = sx(x);
            let _ = write!(
                s,
                r#"<line class="resume" x1="{px:.2}" y1="{TOP}" x2="{px:.2}" y2="{:.2}"><title>resumed</title></line>"#,
                TOP + plot_h
            );
        }
        for series in &self.series {
            let points: Vec<String> = series
                .points
                .iter()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .map(|&(x, y)| format!("{:.2},{:.2}", sx(x), sy(y)))
                .collect();
            let _ = write!(
                s,
                r#"<polyline class="series {}" points="{}"><title>{}</title></polyline>"#,
                series.class,
                points.join(" "),
                escape(&series.label)
            );
        }
        let _ = write!(
            s,
            r#"<text class="axis" x="{:.2}" y="{:.2}" text-anchor="middle">{}</text>"#,
            LEFT + plot_w / 2.0,
            HEIGHT - 6.0,
            escape(&self.x_label)
        );
        let _ = write!(
            s,
            r#"<text class="axis" transform="translate(14,{:.2}) rotate(-90)" text-anchor="middle">{}</text>"#,
            TOP + plot_h / 2.0,
            escape(&self.y_label)
        );
        s.push_str("</svg>");
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_one_two_five_steps_inside_the_range() {
        assert_eq!(nice_ticks(0.0, 10.0, 6), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        assert_eq!(nice_ticks(0.13, 0.61, 6), vec![0.2, 0.3, 0.4, 0.5, 0.6]);
        assert_eq!(nice_ticks(3.0, 3.0, 6), vec![3.0]);
    }

    #[test]
    fn plot_maps_points_into_the_frame_and_escapes_text() {
        let plot = Plot {
            title: "a <b> & c".into(),
            class: "quantity",
            series: vec![Series {
                label: "q".into(),
                class: "q",
                points: vec![(0.0, 0.0), (10.0, 5.0)],
            }],
            ..Plot::default()
        };
        let svg = plot.to_svg();
        assert!(svg.contains("a &lt;b&gt; &amp; c"));
        // x 0 maps to the left edge, x 10 to the right edge; y is padded by 5%.
        let pts = svg.split("points=\"").nth(1).unwrap().split('"').next().unwrap();
        let coords: Vec<(f64, f64)> = pts
            .split(' ')
            .map(|p| {
                let (x, y) = p.split_once(',').unwrap();
                (x.parse().unwrap(), y.parse().unwrap())
            })
            .collect();
        assert_eq!(coords[0].0, LEFT);
        assert_eq!(coords[1].0, WIDTH - RIGHT);
        assert!(coords[0].1 > coords[1].1, "larger y is drawn higher");
        assert!(coords[0].1 < HEIGHT - BOTTOM && coords[1].1 > TOP);
    }
}
