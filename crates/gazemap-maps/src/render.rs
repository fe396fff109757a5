//! Pictures of gaze maps, in memory (no I/O): the heat map blended over a background with the
//! viridis colour map (perceptually uniform; `colorous`'s table, from matplotlib), the region
//! contours in white and the target marker as a black circle (as the paper's Fig. 6), a
//! legend with the probability scale, the schematic cabin view used when there is no photo,
//! and the encodings (PNG bytes, YUV4MPEG2 frames).
//!
//! Text uses the DejaVu Sans font embedded in `gazemap-study` (`figure::ensure_font`).

use gazemap_formats::{MarkerGroup, MarkerSet};
use gazemap_study::figure::{FAMILY, ensure_font};
use nalgebra::{Point2, Point3, Vector3};
use plotters::prelude::*;

use crate::MapError;
use crate::contour::Contour;
use crate::scene::SceneCamera;
use crate::surface::Surface;

fn render_error(e: impl std::fmt::Display) -> MapError {
    MapError::Render {
        message: e.to_string(),
    }
}

/// An RGB image, row-major, 3 bytes a pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rgb {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `width · height · 3` bytes.
    pub data: Vec<u8>,
}

impl Rgb {
    /// A uniform image.
    pub fn filled(width: u32, height: u32, colour: [u8; 3]) -> Self {
        let mut data = Vec::with_capacity((width * height * 3) as usize);
        for _ in 0..width * height {
            data.extend_from_slice(&colour);
        }
        Self {
            width,
            height,
            data,
        }
    }

    /// PNG bytes.
    pub fn to_png(&self) -> Result<Vec<u8>, MapError> {
        let img = image::RgbImage::from_raw(self.width, self.height, self.data.clone())
            .ok_or_else(|| render_error("RGB buffer of the wrong size"))?;
        let mut out = std::io::Cursor::new(Vec::new());
        img.write_to(&mut out, image::ImageFormat::Png)
            .map_err(render_error)?;
        Ok(out.into_inner())
    }

    fn pixel(&self, i: usize) -> [f32; 3] {
        let p = &self.data[3 * i..3 * i + 3];
        [f32::from(p[0]), f32::from(p[1]), f32::from(p[2])]
    }
}

/// How a heat map is drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct HeatStyle {
    /// The value shown with the top colour (values above it saturate).
    pub scale_max: f64,
    /// The legend's title.
    pub legend_title: String,
    /// Opacity of the top colour; lower values fade as `opacity · √(v / scale_max)`.
    pub opacity: f32,
}

/// The viridis colour of `t ∈ [0, 1]`.
pub fn viridis(t: f64) -> [u8; 3] {
    let c = colorous::VIRIDIS.eval_continuous(t.clamp(0.0, 1.0));
    [c.r, c.g, c.b]
}

/// Blends a dense map (row-major, image-sized) over the background.
pub fn blend_heat(canvas: &mut Rgb, values: &[f32], style: &HeatStyle) {
    let max = style.scale_max.max(f64::MIN_POSITIVE);
    for (i, v) in values.iter().enumerate() {
        if *v <= 0.0 {
            continue;
        }
        let t = (f64::from(*v) / max).min(1.0);
        let alpha = style.opacity * (t as f32).sqrt();
        if alpha < 0.02 {
            continue;
        }
        let c = viridis(t);
        let b = canvas.pixel(i);
        for k in 0..3 {
            canvas.data[3 * i + k] = (b[k] * (1.0 - alpha) + f32::from(c[k]) * alpha)
                .round()
                .clamp(0.0, 255.0) as u8;
        }
    }
}

/// What goes on top of the heat map.
#[derive(Debug, Clone, Default)]
pub struct Overlay {
    /// Contours (drawn white, thicker for lower levels), with their labels.
    pub contours: Vec<(Contour, String)>,
    /// The target marker's pixel (a black circle), when the frame is labelled.
    pub target: Option<(Point2<f64>, String)>,
    /// Lines of text at the top left.
    pub title: Vec<String>,
    /// Lines of text below the legend (e.g. the shares of an accumulated map).
    pub notes: Vec<String>,
}

fn to_i32(p: &Point2<f64>) -> (i32, i32) {
    (
        p.x.clamp(-1e5, 1e5).round() as i32,
        p.y.clamp(-1e5, 1e5).round() as i32,
    )
}

/// Draws contours, target, legend and text over the canvas.
pub fn draw_overlay(
    canvas: &mut Rgb,
    overlay: &Overlay,
    style: &HeatStyle,
) -> Result<(), MapError> {
    ensure_font();
    let (w, h) = (canvas.width, canvas.height);
    let root = BitMapBackend::with_buffer(&mut canvas.data, (w, h)).into_drawing_area();
    let scale = (f64::from(h) / 720.0).max(0.5);
    let font_px = (15.0 * scale).round();
    let white_text = TextStyle::from((FAMILY, font_px).into_font()).color(&WHITE);
    let black_text = TextStyle::from((FAMILY, font_px).into_font()).color(&BLACK);
    for (k, (contour, label)) in overlay.contours.iter().enumerate() {
        let width = if k == 0 { 3 } else { 2 };
        for line in &contour.polylines {
            let pts: Vec<(i32, i32)> = line.iter().map(to_i32).collect();
            // A dark halo keeps the white line readable on light backgrounds.
            root.draw(&PathElement::new(
                pts.clone(),
                BLACK.mix(0.35).stroke_width(width + 2),
            ))
            .map_err(render_error)?;
            root.draw(&PathElement::new(pts, WHITE.stroke_width(width)))
                .map_err(render_error)?;
        }
        // Label at the contour's topmost point inside the image.
        if let Some(top) = contour
            .polylines
            .iter()
            .flatten()
            .filter(|p| p.x >= 0.0 && p.y >= 0.0 && p.x < f64::from(w) && p.y < f64::from(h))
            .min_by(|a, b| a.y.total_cmp(&b.y))
        {
            let (x, y) = to_i32(top);
            root.draw(&Text::new(
                label.clone(),
                (x + 4, y - font_px as i32 - 2),
                white_text.clone(),
            ))
            .map_err(render_error)?;
        }
    }
    if let Some((p, label)) = &overlay.target {
        let (x, y) = to_i32(p);
        let r = (9.0 * scale).round() as i32;
        root.draw(&Circle::new((x, y), r + 2, WHITE.stroke_width(2)))
            .map_err(render_error)?;
        root.draw(&Circle::new((x, y), r, BLACK.stroke_width(3)))
            .map_err(render_error)?;
        root.draw(&Text::new(
            label.clone(),
            (x + r + 4, y + r),
            black_text.clone(),
        ))
        .map_err(render_error)?;
    }
    // Legend: a vertical colour bar at the right, ticks at 0, ½ and the top of the scale.
    let bar_w = (18.0 * scale) as i32;
    let bar_h = (f64::from(h) * 0.45) as i32;
    let x0 = w as i32 - bar_w - (95.0 * scale) as i32;
    let y0 = (48.0 * scale) as i32;
    root.draw(&Rectangle::new(
        [
            (x0 - (8.0 * scale) as i32, y0 - (34.0 * scale) as i32),
            (w as i32 - 4, y0 + bar_h + (14.0 * scale) as i32),
        ],
        BLACK.mix(0.55).filled(),
    ))
    .map_err(render_error)?;
    for k in 0..bar_h {
        let t = 1.0 - f64::from(k) / f64::from(bar_h - 1);
        let c = viridis(t);
        root.draw(&Rectangle::new(
            [(x0, y0 + k), (x0 + bar_w, y0 + k + 1)],
            RGBColor(c[0], c[1], c[2]).filled(),
        ))
        .map_err(render_error)?;
    }
    root.draw(&Rectangle::new(
        [(x0, y0), (x0 + bar_w, y0 + bar_h)],
        WHITE.stroke_width(1),
    ))
    .map_err(render_error)?;
    let small = TextStyle::from((FAMILY, (13.0 * scale).round()).into_font()).color(&WHITE);
    root.draw(&Text::new(
        style.legend_title.clone(),
        (x0 - (4.0 * scale) as i32, y0 - (28.0 * scale) as i32),
        small.clone(),
    ))
    .map_err(render_error)?;
    for (frac, v) in [
        (0.0, style.scale_max),
        (0.5, style.scale_max / 2.0),
        (1.0, 0.0),
    ] {
        let y = y0 + (frac * f64::from(bar_h)) as i32;
        root.draw(&PathElement::new(
            vec![(x0 + bar_w, y), (x0 + bar_w + 5, y)],
            WHITE,
        ))
        .map_err(render_error)?;
        root.draw(&Text::new(
            format_value(v),
            (x0 + bar_w + 8, y - 7),
            small.clone(),
        ))
        .map_err(render_error)?;
    }
    let line_h = (font_px * 1.35) as i32;
    if !overlay.title.is_empty() {
        let longest = overlay
            .title
            .iter()
            .map(|s| s.chars().count())
            .max()
            .unwrap_or(0) as f64;
        root.draw(&Rectangle::new(
            [
                (4, 4),
                (
                    (12.0 + longest * font_px * 0.56) as i32,
                    10 + line_h * overlay.title.len() as i32,
                ),
            ],
            BLACK.mix(0.55).filled(),
        ))
        .map_err(render_error)?;
        for (k, t) in overlay.title.iter().enumerate() {
            root.draw(&Text::new(
                t.clone(),
                (10, 8 + line_h * k as i32),
                white_text.clone(),
            ))
            .map_err(render_error)?;
        }
    }
    if !overlay.notes.is_empty() {
        let top = y0 + bar_h + (24.0 * scale) as i32;
        let longest = overlay
            .notes
            .iter()
            .map(|s| s.chars().count())
            .max()
            .unwrap_or(0) as f64;
        let left = (w as i32 - 8 - (longest * 13.0 * scale * 0.56) as i32).max(4);
        root.draw(&Rectangle::new(
            [
                (left - 6, top - 4),
                (
                    w as i32 - 4,
                    top + 4 + (13.0 * scale * 1.35) as i32 * overlay.notes.len() as i32,
                ),
            ],
            BLACK.mix(0.55).filled(),
        ))
        .map_err(render_error)?;
        // "label\tvalue": the value right-aligned at the box's right edge.
        for (k, t) in overlay.notes.iter().enumerate() {
            let y = top + (13.0 * scale * 1.35) as i32 * k as i32;
            let (label, value) = t.split_once('\t').unwrap_or((t.as_str(), ""));
            root.draw(&Text::new(label.to_owned(), (left, y), small.clone()))
                .map_err(render_error)?;
            if !value.is_empty() {
                let (vw, _) = root
                    .estimate_text_size(value, &small)
                    .map_err(render_error)?;
                root.draw(&Text::new(
                    value.to_owned(),
                    (w as i32 - 12 - vw as i32, y),
                    small.clone(),
                ))
                .map_err(render_error)?;
            }
        }
    }
    root.present().map_err(render_error)?;
    Ok(())
}

/// A value of the legend: `0`, or three significant digits in scientific notation.
pub fn format_value(v: f64) -> String {
    if v == 0.0 {
        "0".to_owned()
    } else if (0.01..1000.0).contains(&v.abs()) {
        format!("{v:.3}")
    } else {
        format!("{v:.2e}")
    }
}

/// Size of a marker's schematic shape (width, height, metres) by group.
fn shape_size(group: MarkerGroup, name: &str) -> (f64, f64) {
    match group {
        MarkerGroup::Mirror if name.contains("rear") => (0.26, 0.07),
        MarkerGroup::Mirror => (0.17, 0.11),
        MarkerGroup::SideWindow => (0.50, 0.34),
        MarkerGroup::Speedometer => (0.32, 0.13),
        MarkerGroup::Radio => (0.20, 0.10),
        MarkerGroup::Gear => (0.07, 0.07),
        MarkerGroup::Windshield | MarkerGroup::Other => (0.0, 0.0),
    }
}

fn shape_colour(group: MarkerGroup) -> (RGBColor, RGBColor) {
    match group {
        MarkerGroup::Mirror => (RGBColor(150, 165, 180), RGBColor(235, 235, 235)),
        MarkerGroup::SideWindow => (RGBColor(160, 185, 205), RGBColor(210, 210, 210)),
        MarkerGroup::Speedometer => (RGBColor(30, 30, 34), RGBColor(170, 170, 170)),
        MarkerGroup::Radio => (RGBColor(45, 45, 50), RGBColor(170, 170, 170)),
        MarkerGroup::Gear => (RGBColor(25, 25, 25), RGBColor(170, 170, 170)),
        _ => (RGBColor(90, 90, 90), RGBColor(200, 200, 200)),
    }
}

/// Projects a closed 3-D polygon (edges subdivided, so that lens distortion bends them); `None`
/// if a point is behind the camera.
fn project_polygon(camera: &SceneCamera, corners: &[Point3<f64>]) -> Option<Vec<(i32, i32)>> {
    const STEPS: usize = 24;
    let mut out = Vec::with_capacity(corners.len() * STEPS);
    for k in 0..corners.len() {
        let (a, b) = (corners[k], corners[(k + 1) % corners.len()]);
        for s in 0..STEPS {
            let p = a + (b - a) * (s as f64 / STEPS as f64);
            out.push(to_i32(&camera.project(&p)?));
        }
    }
    Some(out)
}

/// The schematic cabin view through `camera`: the windshield (outline of the windshield
/// markers' plane, the road beyond it), side windows, mirrors, instrument cluster, radio, gear
/// lever, and every marker with its id. Shapes are rectangles of typical sizes centred on
/// their markers, facing `head`; "up" is the camera's `−y` axis.
pub fn cabin_view(
    camera: &SceneCamera,
    markers: &MarkerSet,
    head: &Point3<f64>,
) -> Result<Rgb, MapError> {
    ensure_font();
    let (w, h) = camera.size();
    let mut canvas = Rgb::filled(w, h, [58, 58, 64]);
    {
        let root = BitMapBackend::with_buffer(&mut canvas.data, (w, h)).into_drawing_area();
        let scale = (f64::from(h) / 720.0).max(0.5);
        let up_cam = -camera.direction_in_driver_camera(&Vector3::y());
        if let Ok(Surface::Plane(ws)) =
            Surface::windshield(markers, crate::surface::DEFAULT_WINDSHIELD_MARGIN_M)
        {
            let outline = ws.outline_points();
            if let Some(poly) = project_polygon(camera, &outline) {
                root.draw(&Polygon::new(
                    poly.clone(),
                    RGBColor(176, 198, 218).filled(),
                ))
                .map_err(render_error)?;
                let mut closed = poly.clone();
                closed.push(poly[0]);
                root.draw(&PathElement::new(
                    closed,
                    RGBColor(25, 25, 28).stroke_width(6),
                ))
                .map_err(render_error)?;
            }
        }
        let mut shapes: Vec<_> = markers
            .iter()
            .filter(|m| m.group != MarkerGroup::Windshield)
            .collect();
        // Far shapes first, so near ones cover them.
        shapes.sort_by(|a, b| {
            (b.position_m - head)
                .norm()
                .total_cmp(&(a.position_m - head).norm())
        });
        for m in shapes {
            let (sw, sh) = shape_size(m.group, &m.name);
            if sw == 0.0 {
                continue;
            }
            let view = (m.position_m - head).normalize();
            let right = view.cross(&up_cam);
            if right.norm() < 1e-6 {
                continue;
            }
            let right = right.normalize();
            let up = right.cross(&view).normalize();
            let c = m.position_m;
            let (fill, edge) = shape_colour(m.group);
            let corners: Vec<Point3<f64>> = if m.group == MarkerGroup::Gear {
                (0..16)
                    .map(|k| {
                        let a = std::f64::consts::TAU * k as f64 / 16.0;
                        c + right * (sw / 2.0 * a.cos()) + up * (sh / 2.0 * a.sin())
                    })
                    .collect()
            } else {
                vec![
                    c - right * (sw / 2.0) - up * (sh / 2.0),
                    c + right * (sw / 2.0) - up * (sh / 2.0),
                    c + right * (sw / 2.0) + up * (sh / 2.0),
                    c - right * (sw / 2.0) + up * (sh / 2.0),
                ]
            };
            if let Some(poly) = project_polygon(camera, &corners) {
                root.draw(&Polygon::new(poly.clone(), fill.filled()))
                    .map_err(render_error)?;
                let mut closed = poly.clone();
                closed.push(poly[0]);
                root.draw(&PathElement::new(closed, edge.stroke_width(2)))
                    .map_err(render_error)?;
            }
        }
        let font = TextStyle::from((FAMILY, (14.0 * scale).round()).into_font())
            .color(&RGBColor(255, 200, 60));
        for m in markers.iter() {
            if let Some(p) = camera.project(&m.position_m) {
                let (x, y) = to_i32(&p);
                root.draw(&Circle::new(
                    (x, y),
                    (4.0 * scale) as i32,
                    RGBColor(255, 170, 0).filled(),
                ))
                .map_err(render_error)?;
                root.draw(&Text::new(m.id.to_string(), (x + 6, y - 18), font.clone()))
                    .map_err(render_error)?;
            }
        }
        root.present().map_err(render_error)?;
    }
    Ok(canvas)
}

/// The frame rate of a rendered YUV4MPEG2 stream unless one is given (the study's cameras'),
/// frames per second.
pub const DEFAULT_Y4M_FPS: u32 = 30;

/// The YUV4MPEG2 stream header (4:4:4, BT.601 limited range, progressive, square pixels).
pub fn y4m_header(width: u32, height: u32, fps: u32) -> String {
    format!("YUV4MPEG2 W{width} H{height} F{fps}:1 Ip A1:1 C444 XCOLORRANGE=LIMITED\n")
}

/// One YUV4MPEG2 frame (`FRAME` line and the Y, Cb, Cr planes) of an RGB image: BT.601
/// limited range, `Y = 16 + (65.481 R + 128.553 G + 24.966 B)`, `Cb = 128 + (−37.797 R −
/// 74.203 G + 112 B)`, `Cr = 128 + (112 R − 93.786 G − 18.214 B)` with R, G, B in [0, 1].
pub fn y4m_frame(rgb: &Rgb) -> Vec<u8> {
    let n = (rgb.width * rgb.height) as usize;
    let mut out = Vec::with_capacity(6 + 3 * n);
    out.extend_from_slice(b"FRAME\n");
    let mut planes = [vec![0u8; n], vec![0u8; n], vec![0u8; n]];
    let [py, pb, pr] = &mut planes;
    for (i, ((y_out, cb_out), cr_out)) in py
        .iter_mut()
        .zip(pb.iter_mut())
        .zip(pr.iter_mut())
        .enumerate()
    {
        let [r, g, b] = rgb.pixel(i).map(|c| c / 255.0);
        let y = 16.0 + 65.481 * r + 128.553 * g + 24.966 * b;
        let cb = 128.0 - 37.797 * r - 74.203 * g + 112.0 * b;
        let cr = 128.0 + 112.0 * r - 93.786 * g - 18.214 * b;
        *y_out = y.round().clamp(0.0, 255.0) as u8;
        *cb_out = cb.round().clamp(0.0, 255.0) as u8;
        *cr_out = cr.round().clamp(0.0, 255.0) as u8;
    }
    for p in &planes {
        out.extend_from_slice(p);
    }
    out
}
