//! Per-frame probability maps in a scene camera's image, and their accumulation over a drive.
//!
//! The value of pixel `(i, j)` is the probability that the gaze lands in it:
//!
//! ```text
//! P_ij = f_C(d_ij) · Ω_head,ij = f_C(d_ij) · Ω_camera,ij · (|X − o|² / |X − p|²) · (|n · d| / |n · r|)
//! ```
//!
//! with `X` where the pixel's ray `o + t r` meets the surface, `d` the unit direction from the
//! head `p` to `X`, `f_C` the density per steradian of [`DirectionDensity`] and the solid-angle
//! conversion of [`crate::surface`]. A map therefore sums to the probability mass that lands on
//! the surface inside the image.
//!
//! **Tail cut-off.** Only directions with `dθ² + dφ² ≤ c`, `c = −2 ln ε` (the χ²₂ quantile of
//! `1 − ε`) are evaluated, so a map drops mass `ε` of the Gaussian in angle space
//! ([`MapOptions::tail_mass`], default `1e-6`). The pixels that can hold such directions lie
//! in the bounding box of the projected boundary of that region (`TAIL_BOUNDARY_POINTS`
//! points, padded); when part of the boundary does not project (it leaves the surface or goes
//! behind the camera), the whole image is evaluated. Pixels whose ray misses the surface, or
//! that the lens model cannot produce, hold 0: nothing is wrapped.

use nalgebra::{Point2, Point3, Vector3};
use rayon::prelude::*;

use crate::density::DirectionDensity;
use crate::scene::{RayTable, SceneCamera};
use crate::surface::Surface;

/// Boundary points of the tail region projected to find the bounding box.
pub const TAIL_BOUNDARY_POINTS: usize = 96;

/// Options of a map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapOptions {
    /// Mass of the angle-space Gaussian beyond the evaluated region, in (0, 1).
    pub tail_mass: f64,
}

impl Default for MapOptions {
    /// `tail_mass = 1e-6` (`dθ² + dφ² ≤ 27.6`, 5.26 σ).
    fn default() -> Self {
        Self { tail_mass: 1e-6 }
    }
}

impl MapOptions {
    /// The cut-off `c = −2 ln ε` on `dθ² + dφ²`.
    pub fn cutoff(&self) -> f64 {
        -2.0 * self.tail_mass.ln()
    }
}

/// A rectangle of pixels `[x0, x1) × [y0, y1)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelRect {
    /// First column.
    pub x0: usize,
    /// First row.
    pub y0: usize,
    /// One past the last column.
    pub x1: usize,
    /// One past the last row.
    pub y1: usize,
}

impl PixelRect {
    /// Columns.
    pub fn width(&self) -> usize {
        self.x1 - self.x0
    }

    /// Rows.
    pub fn height(&self) -> usize {
        self.y1 - self.y0
    }

    /// Pixels.
    pub fn area(&self) -> usize {
        self.width() * self.height()
    }
}

/// One frame's probability map: values inside a rectangle of the image, 0 elsewhere.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameMap {
    width: usize,
    height: usize,
    rect: PixelRect,
    /// Row-major values inside `rect`.
    values: Vec<f32>,
}

impl FrameMap {
    /// An all-zero map.
    pub fn empty(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            rect: PixelRect {
                x0: 0,
                y0: 0,
                x1: 0,
                y1: 0,
            },
            values: Vec::new(),
        }
    }

    /// Image width.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Image height.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The evaluated rectangle.
    pub fn rect(&self) -> PixelRect {
        self.rect
    }

    /// The probability of pixel `(i, j)`.
    pub fn get(&self, i: usize, j: usize) -> f32 {
        let r = &self.rect;
        if i >= r.x0 && i < r.x1 && j >= r.y0 && j < r.y1 {
            self.values[(j - r.y0) * r.width() + (i - r.x0)]
        } else {
            0.0
        }
    }

    /// The whole image, row-major.
    pub fn to_dense(&self) -> Vec<f32> {
        let mut out = vec![0.0f32; self.width * self.height];
        self.add_to_f32(&mut out);
        out
    }

    fn add_to_f32(&self, out: &mut [f32]) {
        let r = &self.rect;
        for (row, j) in (r.y0..r.y1).enumerate() {
            let src = &self.values[row * r.width()..(row + 1) * r.width()];
            let dst = &mut out[j * self.width + r.x0..j * self.width + r.x1];
            for (d, s) in dst.iter_mut().zip(src) {
                *d += s;
            }
        }
    }

    /// Adds the map into an image-sized accumulator.
    pub fn add_to(&self, acc: &mut [f64]) {
        let r = &self.rect;
        for (row, j) in (r.y0..r.y1).enumerate() {
            let src = &self.values[row * r.width()..(row + 1) * r.width()];
            let dst = &mut acc[j * self.width + r.x0..j * self.width + r.x1];
            for (d, s) in dst.iter_mut().zip(src) {
                *d += f64::from(*s);
            }
        }
    }

    /// Total probability in the image (in f64).
    pub fn mass(&self) -> f64 {
        self.values.iter().map(|v| f64::from(*v)).sum()
    }

    /// The largest pixel probability.
    pub fn max(&self) -> f32 {
        self.values.iter().copied().fold(0.0, f32::max)
    }
}

/// Everything fixed over a drive: the scene camera, its ray table and the surface.
#[derive(Debug, Clone)]
pub struct MapScene {
    /// The camera the map is drawn in.
    pub camera: SceneCamera,
    /// Its rays.
    pub rays: RayTable,
    /// The surface.
    pub surface: Surface,
}

impl MapScene {
    /// A scene (computes the ray table).
    pub fn new(camera: SceneCamera, surface: Surface) -> Self {
        let rays = RayTable::new(&camera);
        Self {
            camera,
            rays,
            surface,
        }
    }

    /// The same camera and rays with another surface (e.g. a per-frame sphere radius).
    pub fn with_surface(&self, surface: Surface) -> MapSceneRef<'_> {
        MapSceneRef {
            camera: &self.camera,
            rays: &self.rays,
            surface,
        }
    }

    /// A borrowed view with this scene's own surface.
    pub fn view(&self) -> MapSceneRef<'_> {
        self.with_surface(self.surface.clone())
    }
}

/// A scene camera and its rays, borrowed, with a surface.
#[derive(Debug, Clone)]
pub struct MapSceneRef<'a> {
    /// The camera.
    pub camera: &'a SceneCamera,
    /// Its rays.
    pub rays: &'a RayTable,
    /// The surface.
    pub surface: Surface,
}

impl MapSceneRef<'_> {
    /// The pixel where the gaze direction `d` (unit, C) from the head lands: on the surface,
    /// then through the camera. `None` off the surface or behind the camera.
    pub fn pixel_of_direction(&self, head: &Point3<f64>, d: &Vector3<f64>) -> Option<Point2<f64>> {
        let x = self.surface.hit_from_head(head, d)?;
        self.camera.project(&x)
    }

    /// The pixel of a point of C (`None` behind the camera).
    pub fn pixel_of_point(&self, x: &Point3<f64>) -> Option<Point2<f64>> {
        self.camera.project(x)
    }

    /// The rectangle that can hold the tail region's directions (see the module docs).
    pub fn tail_rect(
        &self,
        head: &Point3<f64>,
        density: &DirectionDensity,
        options: &MapOptions,
    ) -> PixelRect {
        let (w, h) = (self.rays.width(), self.rays.height());
        let full = PixelRect {
            x0: 0,
            y0: 0,
            x1: w,
            y1: h,
        };
        let Ok(region) = density.density_ellipse(1.0 - options.tail_mass) else {
            return full;
        };
        let unbounded = self.surface.unbounded();
        let mut pts = Vec::with_capacity(TAIL_BOUNDARY_POINTS + 1);
        let mut angles = DirectionDensity::boundary_angles(&region, TAIL_BOUNDARY_POINTS);
        angles.push((region.theta, region.phi));
        for (t, p) in angles {
            let d = density.camera_direction(t, p);
            let Some(x) = unbounded.hit_from_head(head, &d) else {
                return full;
            };
            let Some(px) = self.camera.project(&x) else {
                return full;
            };
            if !(px.x.is_finite() && px.y.is_finite()) {
                return full;
            }
            pts.push(px);
        }
        let (mut lo, mut hi) = (pts[0], pts[0]);
        let mut chord: f64 = 0.0;
        for (k, p) in pts.iter().enumerate() {
            lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
            hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
            if k > 0 && k < TAIL_BOUNDARY_POINTS {
                chord = chord.max((p - pts[k - 1]).norm());
            }
        }
        // A chord of length ℓ of a smooth convex-ish curve sampled this densely bulges by well
        // under ℓ/4; two more pixels for the pixel footprint.
        let pad = chord / 4.0 + 2.0;
        let clamp = |v: f64, n: usize| v.clamp(0.0, n as f64) as usize;
        let rect = PixelRect {
            x0: clamp((lo.x - pad).floor(), w),
            y0: clamp((lo.y - pad).floor(), h),
            x1: clamp((hi.x + pad).ceil(), w),
            y1: clamp((hi.y + pad).ceil(), h),
        };
        if rect.x1 <= rect.x0 || rect.y1 <= rect.y0 {
            PixelRect {
                x0: 0,
                y0: 0,
                x1: 0,
                y1: 0,
            }
        } else {
            rect
        }
    }

    /// The probability of one pixel (0 off the surface, without a ray, or beyond the cut-off).
    #[inline]
    pub fn pixel_probability(
        &self,
        head: &Point3<f64>,
        density: &DirectionDensity,
        cutoff: f64,
        i: usize,
        j: usize,
    ) -> f64 {
        let omega = self.rays.solid_angle(i, j);
        if omega == 0.0 {
            return 0.0;
        }
        let r = self.rays.direction(i, j);
        let mut total = 0.0;
        for hit in self
            .surface
            .hits_from_camera(head, &self.rays.origin(), &r)
            .into_iter()
            .flatten()
        {
            let (f, m2) = density.per_steradian(&hit.direction);
            if m2 <= cutoff && f.is_finite() {
                total += f * hit.solid_angle_ratio;
            }
        }
        total * omega
    }

    /// One frame's map evaluated exactly at every pixel of the tail rectangle (the reference
    /// of [`MapSceneRef::frame_map`]).
    pub fn frame_map_exact(
        &self,
        head: &Point3<f64>,
        density: &DirectionDensity,
        options: &MapOptions,
    ) -> FrameMap {
        let (w, h) = (self.rays.width(), self.rays.height());
        let rect = self.tail_rect(head, density, options);
        let cutoff = options.cutoff();
        let mut values = Vec::with_capacity(rect.area());
        for j in rect.y0..rect.y1 {
            for i in rect.x0..rect.x1 {
                values.push(self.pixel_probability(head, density, cutoff, i, j) as f32);
            }
        }
        FrameMap {
            width: w,
            height: h,
            rect,
            values,
        }
    }
}

/// Spacing of the exactly evaluated nodes of [`MapSceneRef::frame_map`], pixels.
pub const NODE_SPACING: usize = 8;

/// A node of the interpolation grid: `(dθ, dφ, log f₀ + ln Ω_head)`, or `None` off the surface.
type Node = Option<[f32; 3]>;

/// `e^x` in f32 for `x ≤ 0` (Cody–Waite reduction, degree-6 polynomial; relative error below
/// 1e-6 against `f64::exp`, tested), branch-free so the pixel loops vectorize.
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    // Adding 1.5·2²³ rounds to the nearest integer (no `round` call, which would not vectorize).
    const SHIFT: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 0.0);
    let k = (x * std::f32::consts::LOG2_E + SHIFT) - SHIFT;
    // Cephes' split of ln 2: C1 has few mantissa bits, so k·C1 is exact.
    let r = x - k * 0.693_359_4 + k * 2.121_944_4e-4;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    p * f32::from_bits(((k as i32 + 127) << 23) as u32)
}

impl MapSceneRef<'_> {
    /// The node values at pixel `(i, j)` (see [`Node`]).
    fn node(&self, head: &Point3<f64>, density: &DirectionDensity, i: usize, j: usize) -> Node {
        let omega = self.rays.solid_angle(i, j);
        if omega == 0.0 {
            return None;
        }
        let r = self.rays.direction(i, j);
        let hit = self
            .surface
            .hit_from_camera(head, &self.rays.origin(), &r)?;
        let (dt, dp, log_f0) = density.offsets(&hit.direction);
        let l = log_f0 + (omega * hit.solid_angle_ratio).ln();
        (dt.is_finite() && dp.is_finite() && l.is_finite())
            .then_some([dt as f32, dp as f32, l as f32])
    }

    /// One frame's map: the head at `head`, the gaze density `density`.
    ///
    /// The smooth parts of the pixel probability — the normalized offsets `dθ`, `dφ` and
    /// `ln(f₀ Ω_head)` — are evaluated exactly on a grid of nodes every [`NODE_SPACING`]
    /// pixels and bilinearly interpolated in between; the Gaussian `exp(−(dθ² + dφ²)/2)` is
    /// then evaluated at every pixel. Blocks with a node off the surface, across the θ cut
    /// at ±π, or a sphere seen from outside (two points per ray) are evaluated exactly
    /// ([`MapSceneRef::frame_map_exact`]). A test bounds the difference to the exact map.
    pub fn frame_map(
        &self,
        head: &Point3<f64>,
        density: &DirectionDensity,
        options: &MapOptions,
    ) -> FrameMap {
        if let Surface::Sphere { radius_m } = self.surface
            && (self.rays.origin() - head).norm() >= radius_m
        {
            return self.frame_map_exact(head, density, options);
        }
        let (w, h) = (self.rays.width(), self.rays.height());
        let rect = self.tail_rect(head, density, options);
        let cutoff = options.cutoff();
        let mut values = vec![0.0f32; rect.area()];
        if rect.area() == 0 {
            return FrameMap {
                width: w,
                height: h,
                rect,
                values,
            };
        }
        let grid = |lo: usize, hi: usize| -> Vec<usize> {
            let mut v: Vec<usize> = (lo..hi).step_by(NODE_SPACING).collect();
            if *v.last().expect("non-empty") != hi - 1 {
                v.push(hi - 1);
            }
            v
        };
        let xs = grid(rect.x0, rect.x1);
        let ys = grid(rect.y0, rect.y1);
        let nodes: Vec<Node> = ys
            .iter()
            .flat_map(|&j| xs.iter().map(move |&i| (i, j)))
            .map(|(i, j)| self.node(head, density, i, j))
            .collect();
        let nx = xs.len();
        let rw = rect.width();
        let cut = cutoff as f32;
        for by in 0..ys.len().saturating_sub(1).max(1) {
            let (ya, yb) = (ys[by], *ys.get(by + 1).unwrap_or(&ys[by]));
            // Rows of this block: [ya, yb), the last block also its bottom row.
            let last_row = by + 2 >= ys.len();
            let row_end = if last_row { yb + 1 } else { yb };
            for bx in 0..nx.saturating_sub(1).max(1) {
                let (xa, xb) = (xs[bx], *xs.get(bx + 1).unwrap_or(&xs[bx]));
                let last_col = bx + 2 >= nx;
                let col_end = if last_col { xb + 1 } else { xb };
                let at = |ix: usize, iy: usize| nodes[iy * nx + ix];
                let c = [
                    at(bx, by),
                    at((bx + 1).min(nx - 1), by),
                    at(bx, (by + 1).min(ys.len() - 1)),
                    at((bx + 1).min(nx - 1), (by + 1).min(ys.len() - 1)),
                ];
                let smooth = match c {
                    [Some(a), Some(b), Some(p), Some(q)] => {
                        let (lo, hi) = [a[0], b[0], p[0], q[0]]
                            .iter()
                            .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, u), v| {
                                (l.min(*v), u.max(*v))
                            });
                        // Across the θ cut the offsets jump by 2π/σθ (whitened).
                        let jump = density.half_theta_jump();
                        ((hi - lo) as f64) < jump
                    }
                    _ => false,
                };
                if !smooth {
                    for j in ya..row_end {
                        for i in xa..col_end {
                            values[(j - rect.y0) * rw + (i - rect.x0)] =
                                self.pixel_probability(head, density, cutoff, i, j) as f32;
                        }
                    }
                    continue;
                }
                let [a, b, p, q] = c.map(|v| v.expect("checked"));
                let dy = (yb - ya).max(1) as f32;
                let dx = (xb - xa).max(1) as f32;
                for j in ya..row_end {
                    let ty = (j - ya) as f32 / dy;
                    let left: [f32; 3] = std::array::from_fn(|k| a[k] + (p[k] - a[k]) * ty);
                    let right: [f32; 3] = std::array::from_fn(|k| b[k] + (q[k] - b[k]) * ty);
                    let step: [f32; 3] = std::array::from_fn(|k| (right[k] - left[k]) / dx);
                    let row = &mut values[(j - rect.y0) * rw + (xa - rect.x0)
                        ..(j - rect.y0) * rw + (col_end - rect.x0)];
                    for (n, v) in row.iter_mut().enumerate() {
                        let t = n as f32;
                        let u = left[0] + step[0] * t;
                        let w = left[1] + step[1] * t;
                        let l = left[2] + step[2] * t;
                        let m2 = u * u + w * w;
                        let e = exp_f32(l - 0.5 * m2);
                        *v = if m2 <= cut { e } else { 0.0 };
                    }
                }
            }
        }
        FrameMap {
            width: w,
            height: h,
            rect,
            values,
        }
    }
}

/// The sum of many frames' maps (a drive's gaze heat map), image-sized, row-major.
///
/// `frame(k)` gives frame `k`'s map (or `None` for a frame without a prediction). Frames are
/// summed in chunks of `CHUNK` consecutive frames, chunks in parallel, and the chunk sums are
/// added in chunk order: the result does not depend on the number of threads.
pub fn accumulate<F>(
    frames: usize,
    width: usize,
    height: usize,
    frame: F,
    done: &(dyn Fn(usize) + Sync),
) -> Vec<f64>
where
    F: Fn(usize) -> Option<FrameMap> + Sync,
{
    const CHUNK: usize = 256;
    let chunks = frames.div_ceil(CHUNK);
    let wave = rayon::current_num_threads().max(1) * 2;
    let mut total = vec![0.0f64; width * height];
    let mut start = 0;
    while start < chunks {
        let end = (start + wave).min(chunks);
        let sums: Vec<Vec<f64>> = (start..end)
            .into_par_iter()
            .map(|c| {
                let mut acc = vec![0.0f64; width * height];
                let range = c * CHUNK..((c + 1) * CHUNK).min(frames);
                let n = range.len();
                for k in range {
                    if let Some(m) = frame(k) {
                        m.add_to(&mut acc);
                    }
                }
                done(n);
                acc
            })
            .collect();
        for s in sums {
            for (t, v) in total.iter_mut().zip(&s) {
                *t += v;
            }
        }
        start = end;
    }
    total
}
