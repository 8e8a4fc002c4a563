//! What every plot shares: plotters drawing into SVG, nice axes with units,
//! a colour-blind-safe palette.
//!
//! Plotters lays out the charts (axes, ticks, legends, series); its SVG
//! backend writes each primitive. [`Svg`] wraps that backend so the
//! primitives drawn while a class is set ([`Tags::set`]) land in one
//! `<g class="…">`: the output stays testable (`speed`, `legend`, `limit`,
//! …) and styleable. Text is left to the SVG viewer (`<text>` elements);
//! plotters only estimates its size for the layout, with its built-in
//! estimate, so no font files are read (plotters' `ttf`/`ab_glyph`
//! features are off).

use std::cell::RefCell;
use std::io;
use std::rc::Rc;

use plotters::backend::SVGBackend;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters_backend::{
    BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingErrorKind,
};

/// Okabe–Ito colours (distinguishable with every common colour-vision
/// deficiency).
pub const BLUE: RGBColor = RGBColor(0x00, 0x72, 0xB2);
pub const ORANGE: RGBColor = RGBColor(0xE6, 0x9F, 0x00);
pub const GREEN: RGBColor = RGBColor(0x00, 0x9E, 0x73);
pub const VERMILLION: RGBColor = RGBColor(0xD5, 0x5E, 0x00);
pub const PURPLE: RGBColor = RGBColor(0xCC, 0x79, 0xA7);
pub const GREY: RGBColor = RGBColor(0x99, 0x99, 0x99);
pub const DARK: RGBColor = RGBColor(0x33, 0x33, 0x33);

type Error = DrawingErrorKind<io::Error>;

/// Drawing failed (plotters into a string: only a bug gets here).
pub fn drawing_error<E: std::fmt::Debug>(e: E) -> String {
    format!("plot: {e:?}")
}

#[derive(Default)]
struct Body {
    svg: String,
    class: Option<String>,
    open: Option<String>,
}

/// Sets the class of what is drawn next.
#[derive(Clone)]
pub struct Tags(Rc<RefCell<Body>>);

impl Tags {
    /// Everything drawn from now on goes into `<g class="{class}">`.
    pub fn set(&self, class: &str) {
        self.0.borrow_mut().class = Some(class.to_string());
    }
    /// Untagged from now on.
    pub fn clear(&self) {
        self.0.borrow_mut().class = None;
    }
}

/// A plotters backend writing SVG, with the primitives grouped by class.
pub struct Svg {
    size: (u32, u32),
    body: Rc<RefCell<Body>>,
}

impl Svg {
    /// Draws one primitive through plotters' SVG backend and keeps its
    /// element(s), without that backend's `<svg>` wrapper.
    fn emit(&mut self, f: impl FnOnce(&mut SVGBackend) -> Result<(), Error>) -> Result<(), Error> {
        let mut one = String::new();
        {
            let mut b = SVGBackend::with_string(&mut one, self.size);
            f(&mut b)?;
            b.present()?;
        }
        let inner = one.split_once(">\n").map_or("", |(_, rest)| rest);
        let inner = inner.strip_suffix("</svg>\n").unwrap_or(inner);
        if inner.is_empty() {
            return Ok(());
        }
        let mut b = self.body.borrow_mut();
        if b.open != b.class {
            if b.open.is_some() {
                b.svg.push_str("</g>\n");
            }
            if let Some(c) = b.class.clone() {
                b.svg.push_str(&format!("<g class=\"{}\">\n", escape(&c)));
            }
            b.open = b.class.clone();
        }
        b.svg.push_str(inner);
        Ok(())
    }
}

impl DrawingBackend for Svg {
    type ErrorType = io::Error;

    fn get_size(&self) -> (u32, u32) {
        self.size
    }
    fn ensure_prepared(&mut self) -> Result<(), Error> {
        Ok(())
    }
    fn present(&mut self) -> Result<(), Error> {
        Ok(())
    }
    fn draw_pixel(&mut self, point: BackendCoord, color: BackendColor) -> Result<(), Error> {
        self.emit(|b| b.draw_pixel(point, color))
    }
    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<(), Error> {
        self.emit(|b| b.draw_line(from, to, style))
    }
    fn draw_rect<S: BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), Error> {
        self.emit(|b| b.draw_rect(upper_left, bottom_right, style, fill))
    }
    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result<(), Error> {
        self.emit(|b| b.draw_path(path, style))
    }
    fn draw_circle<S: BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> Result<(), Error> {
        self.emit(|b| b.draw_circle(center, radius, style, fill))
    }
    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> Result<(), Error> {
        self.emit(|b| b.fill_polygon(vert, style))
    }
    fn draw_text<S: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &S,
        pos: BackendCoord,
    ) -> Result<(), Error> {
        self.emit(|b| b.draw_text(text, style, pos))
    }
}

/// A plot being drawn: its root area and the class setter.
pub struct Figure {
    pub root: DrawingArea<Svg, plotters::coord::Shift>,
    pub tags: Tags,
    title: String,
    size: (u32, u32),
}

impl Figure {
    /// A white `width` × `height` px canvas; `title` is the SVG's `<title>`.
    pub fn new(width: u32, height: u32, title: &str) -> Figure {
        let body = Rc::new(RefCell::new(Body::default()));
        let root = Svg {
            size: (width, height),
            body: body.clone(),
        }
        .into_drawing_area();
        let tags = Tags(body);
        tags.set("background");
        let _ = root.fill(&WHITE);
        tags.clear();
        Figure {
            root,
            tags,
            title: title.to_string(),
            size: (width, height),
        }
    }

    /// The SVG document.
    pub fn finish(self) -> String {
        let Figure {
            root,
            tags,
            title,
            size: (w, h),
        } = self;
        drop(root);
        let mut b = tags.0.borrow_mut();
        if b.open.take().is_some() {
            b.svg.push_str("</g>\n");
        }
        format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"sans-serif\">\n<title>{}</title>\n{}</svg>\n",
            escape(&title),
            b.svg
        )
    }
}

pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A "nice" step (1, 2, 2.5 or 5 × 10^n) giving at most about `n` divisions of `span`.
pub fn nice_step(span: f64, n: f64) -> f64 {
    let raw = (span / n.max(1.0)).abs().max(1e-12);
    let mag = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 2.5, 5.0, 10.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw * (1.0 - 1e-9))
        .unwrap_or(10.0 * mag)
}

/// A numeric axis: a range widened to whole steps, ticks at every step.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    pub lo: f64,
    pub hi: f64,
    pub step: f64,
}

impl Axis {
    /// An axis over `lo..hi` (values of the data, limits, …) with about
    /// `n` ticks at round values, ending on ticks.
    pub fn nice(lo: f64, hi: f64, n: f64) -> Axis {
        let (mut lo, mut hi) = if lo.is_finite() && hi.is_finite() {
            (lo.min(hi), lo.max(hi))
        } else {
            (0.0, 1.0)
        };
        if hi - lo < 1e-9 {
            let pad = if lo.abs() > 1e-9 { lo.abs() * 0.1 } else { 1.0 };
            lo -= pad;
            hi += pad;
        }
        let step = nice_step(hi - lo, n);
        Axis {
            lo: (lo / step + 1e-9).floor() * step,
            hi: (hi / step - 1e-9).ceil() * step,
            step,
        }
    }

    /// An axis starting at `lo` exactly (time from 0), ticks from there.
    pub fn from(lo: f64, hi: f64, n: f64) -> Axis {
        let step = nice_step((hi - lo).max(1e-9), n);
        Axis {
            lo,
            hi: lo + (((hi - lo) / step) - 1e-9).ceil().max(1.0) * step,
            step,
        }
    }

    pub fn ticks(&self) -> Vec<f64> {
        let n = ((self.hi - self.lo) / self.step + 1e-6).floor() as i64;
        let first = (self.lo / self.step - 1e-9).ceil() as i64;
        (0..=n)
            .map(|k| (first + k) as f64 * self.step)
            .filter(|v| *v <= self.hi + self.step * 1e-6)
            .map(|v| if v.abs() < self.step * 1e-6 { 0.0 } else { v })
            .collect()
    }

    /// The coordinate with these ticks as its key points.
    pub fn coord(&self) -> Ticked {
        Ticked::new(self.lo, self.hi, self.ticks())
    }

    /// A tick's label: as many decimals as the step needs.
    pub fn label(&self, v: f64) -> String {
        tick_label(v, self.step)
    }
}

/// An f64 coordinate whose grid lines and labels are exactly [`Axis::ticks`].
pub struct Ticked {
    inner: RangedCoordf64,
    ticks: Vec<f64>,
}

impl Ticked {
    /// `lo..hi` with grid lines and labels at `ticks` (categories, bins).
    pub fn new(lo: f64, hi: f64, ticks: Vec<f64>) -> Ticked {
        Ticked {
            inner: (lo..hi).into(),
            ticks,
        }
    }
}

impl Ranged for Ticked {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;
    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        self.inner.map(v, limit)
    }
    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.ticks.clone()
        }
    }
    fn range(&self) -> std::ops::Range<f64> {
        self.inner.range()
    }
}

/// `v` with as many decimals as `step` needs (0.25 → 2, 5 → 0).
pub fn tick_label(v: f64, step: f64) -> String {
    let mut decimals = 0usize;
    while decimals < 6 {
        let scaled = step * 10f64.powi(decimals as i32);
        if (scaled - scaled.round()).abs() < 1e-6 * scaled.abs().max(1.0) {
            break;
        }
        decimals += 1;
    }
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        s.trim_start_matches('-').to_string()
    } else {
        s
    }
}

/// Min/max per pixel column of `(x, y)` points (sorted by x) over
/// `lo..hi` drawn `columns` wide, so an hour of samples keeps its extremes
/// in about 2 × `columns` points.
pub fn decimate(points: &[(f64, f64)], lo: f64, hi: f64, columns: u32) -> Vec<(f64, f64)> {
    if points.len() <= 2 * columns as usize {
        return points.to_vec();
    }
    let scale = f64::from(columns) / (hi - lo).max(1e-12);
    let mut out: Vec<(f64, f64)> = Vec::new();
    let mut i = 0;
    while i < points.len() {
        let col = ((points[i].0 - lo) * scale).floor();
        let mut j = i;
        let (mut min, mut max) = (i, i);
        while j < points.len() && ((points[j].0 - lo) * scale).floor() == col {
            if points[j].1 < points[min].1 {
                min = j;
            }
            if points[j].1 > points[max].1 {
                max = j;
            }
            j += 1;
        }
        let (a, b) = (min.min(max), min.max(max));
        out.push(points[a]);
        if b != a {
            out.push(points[b]);
        }
        i = j;
    }
    out
}

/// Test helpers: the SVG parsed as XML.
#[cfg(test)]
pub mod check {
    use quick_xml::events::Event;

    /// Every `<text>`'s content, with the classes of its enclosing groups.
    pub fn texts(svg: &str) -> Vec<(Vec<String>, String)> {
        let mut reader = quick_xml::Reader::from_str(svg);
        let mut stack: Vec<Option<String>> = Vec::new();
        let mut out = Vec::new();
        let mut in_text = false;
        let mut root = None;
        loop {
            match reader.read_event().expect("well-formed XML") {
                Event::Start(e) => {
                    root.get_or_insert_with(|| e.name().as_ref().to_vec());
                    let class = e
                        .attributes()
                        .map(|a| a.expect("well-formed attribute"))
                        .find(|a| a.key.as_ref() == b"class")
                        .map(|a| String::from_utf8(a.value.to_vec()).unwrap());
                    in_text = e.name().as_ref() == b"text";
                    if in_text {
                        out.push((stack.iter().flatten().cloned().collect(), String::new()));
                    }
                    stack.push(class);
                }
                Event::Empty(e) => {
                    for a in e.attributes() {
                        a.expect("well-formed attribute");
                    }
                }
                Event::Text(t) if in_text => {
                    let s = t.decode().unwrap().into_owned();
                    out.last_mut().unwrap().1.push_str(&s);
                }
                Event::GeneralRef(r) if in_text => {
                    let name = r.decode().unwrap().into_owned();
                    let c = match name.as_str() {
                        "amp" => "&",
                        "lt" => "<",
                        "gt" => ">",
                        "quot" => "\"",
                        "apos" => "'",
                        other => panic!("entity {other}"),
                    };
                    out.last_mut().unwrap().1.push_str(c);
                }
                Event::End(_) => {
                    stack.pop();
                    if in_text {
                        let t = out.last_mut().unwrap();
                        t.1 = t.1.trim().to_string();
                    }
                    in_text = false;
                }
                Event::Eof => break,
                _ => {}
            }
        }
        assert_eq!(root.as_deref(), Some(&b"svg"[..]));
        assert!(stack.is_empty());
        out
    }

    /// The texts inside a group of class `class`.
    pub fn texts_in(svg: &str, class: &str) -> Vec<String> {
        texts(svg)
            .into_iter()
            .filter(|(c, _)| c.iter().any(|c| c.split_whitespace().any(|w| w == class)))
            .map(|(_, t)| t)
            .collect()
    }

    /// Tick labels split into axes: each run of increasing values.
    pub fn axes(labels: &[String]) -> Vec<Vec<f64>> {
        let mut out: Vec<Vec<f64>> = Vec::new();
        for v in labels.iter().filter_map(|t| t.parse::<f64>().ok()) {
            match out.last_mut() {
                Some(a) if a.last().is_some_and(|l| *l < v) => a.push(v),
                _ => out.push(vec![v]),
            }
        }
        out
    }

    /// Whether consecutive ticks are a round step apart (1, 2, 2.5 or 5 × 10^n).
    pub fn round_steps(ticks: &[f64]) -> bool {
        ticks.windows(2).all(|w| {
            let step = w[1] - w[0];
            let mag = 10f64.powf(step.log10().floor());
            [1.0, 2.0, 2.5, 5.0, 10.0]
                .iter()
                .any(|m| (step / mag - m).abs() < 1e-6)
                && (w[0] / step - (w[0] / step).round()).abs() < 1e-6
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_are_round() {
        let a = Axis::nice(-0.03, 7.9, 6.0);
        assert_eq!((a.lo, a.hi, a.step), (-2.0, 8.0, 2.0));
        assert_eq!(a.ticks(), vec![-2.0, 0.0, 2.0, 4.0, 6.0, 8.0]);
        let t = Axis::from(0.0, 3.47, 10.0);
        assert_eq!(t.step, 0.5);
        assert_eq!(t.hi, 3.5);
        assert_eq!(t.label(1.5), "1.5");
        assert_eq!(tick_label(-0.0, 0.25), "0.00");
        assert_eq!(tick_label(0.75, 0.25), "0.75");
        assert_eq!(tick_label(40.0, 20.0), "40");
        let s = Axis::nice(0.0, 0.0, 5.0);
        assert!(s.hi > s.lo);
        assert!(check::round_steps(&Axis::nice(0.0, 0.26, 5.0).ticks()));
        assert!(check::round_steps(&Axis::nice(3.6, 7.21, 5.0).ticks()));
        assert!(!check::round_steps(&[3.60, 5.41, 7.21]));
    }

    #[test]
    fn decimation_keeps_the_extremes() {
        let pts: Vec<(f64, f64)> = (0..10_000)
            .map(|i| (f64::from(i) / 10_000.0, if i == 5_000 { 9.0 } else { 0.0 }))
            .collect();
        let d = decimate(&pts, 0.0, 1.0, 100);
        assert!(d.len() <= 200, "{}", d.len());
        assert!(d.iter().any(|p| p.1 == 9.0));
    }

    #[test]
    fn classes_group_what_is_drawn() {
        let f = Figure::new(200, 100, "t <1>");
        f.tags.set("dot");
        f.root
            .draw(&Circle::new((10, 10), 3, BLUE.filled()))
            .unwrap();
        f.tags.clear();
        f.root
            .draw(&Text::new("hello", (20, 20), ("sans-serif", 12)))
            .unwrap();
        let svg = f.finish();
        assert!(svg.contains("<g class=\"dot\">\n<circle"), "{svg}");
        assert!(svg.contains("<title>t &lt;1&gt;</title>"));
        let texts = check::texts(&svg);
        assert_eq!(texts.last().unwrap().1, "hello");
    }
}
