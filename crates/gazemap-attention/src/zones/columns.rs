//! The zone masses by columns of the predicted Gaussian (the fallback of [`ZoneSet::masses`]'s
//! contours, module `contour`, and, converged, the reference of both; the reference grid of
//! [`super::quadrature`] checks it).
//!
//! For a fixed θ the model-space directions `d(φ) = cos φ·a + sin φ·b`
//! (`a = (−sin θ, 0, −cos θ)`, `b = (0, 1, 0)`) run along a great circle at unit speed, and on
//! it every test of the marker cells is closed form. With the marker vectors in model space
//! (`w = u` in the camera frame, `Rᵀu` in the mean-head frame, `S u` in Eq. 1 space, where
//! `d_camera ∝ S d`) the cosine to a marker is `e·p` with `e = (cos φ, sin φ)` and
//! `p = (a·w, b·w)`, up to the positive factor `1/|S d|`, and `|S d|² = eᵀ D e` with
//! `D = diag(σx² sin²θ + σz² cos²θ, σy²)` (`D = I` without scaling). In `f = D^{1/2} e` (angle
//! γ, an orientation-preserving map of the circle) the nearest marker is the point of
//! `q = D^{−1/2} p` farthest in the direction f, so the cells along the column are the normal
//! cones of the convex hull of the q's, walked by gift wrapping or by the replay of the column
//! before it, verified (module `column`, which owns one column; a tie of markers i, j at the
//! γ of the normal of `q_j − q_i`), and the cut-off `d_camera·u ≥ cos c` is the arc
//! `|γ − ∠q| ≤ acos(cos c / |q|)`. Both are walked with vectors and a pseudo-angle (no
//! trigonometry per step); φ is taken (one `atan2`) only where the zone changes. The column's
//! mass in a zone is therefore a sum of differences of the normal CDF in φ at closed-form
//! boundaries: exact, with no truncation (the window of ±4.5 σφ ends with the tails' mass in
//! its end zones). Over θ the column masses are smooth except at the kinks of module `kinks`
//! (Voronoi vertices, cut-off points on cell edges, tangencies of columns with cut-off circles),
//! found in closed form: those within the whitened radius [`KINK_R`] of the mean break t =
//! Φ(u/2) (`u = (θ − μθ)/σθ`; weight `dp/dt = 2 e^{−3u²/8}` of the mass `p = Φ(u)`) into
//! pieces, each integrated by five-point Gauss–Lobatto (ends shared with the neighbours;
//! an end at a tangency through `x = s²`, so that the square-root onset is smooth), halved
//! while the difference to Simpson's rule on the same nodes exceeds [`PIECE_TOL`] of its
//! width; a piece carrying less than [`SMALL_MASS`] takes Simpson's rule on its ends and middle
//! where the columns' shares there spread by less than the tolerance over its mass (else it is
//! integrated as the others: a zone filling whole columns up to a kink and none after it, as a
//! wide cut-off's cell beside a boundary nearly along the columns, is a peak at the piece's end
//! that Simpson's three nodes miss, up to half the piece's mass). The former adaptive
//! Simpson over dyadic nodes, converged to 1e-9, is the reference
//! ([`ZoneSet::masses_converged_of`]). A frame whose mean's certified margin exceeds the angular
//! radius of the r = 5.26 disk (mass beyond 1e-6) takes one classification.

use std::f64::consts::PI;

use gazemap_study::GazeDistribution;
use gazemap_study::model::TargetFrame;
use nalgebra::{Point3, Vector3};

use super::column::{ColumnScratch, Columns, atan2_fast};
use super::contour::{self, ContourScratch};
use super::converged::{CONVERGED, simpson_all};
use super::kinks::{CellGeometry, Kink};
use super::quadrature::GridWorkspace;
use super::{AngleGaussian, ZoneSet, to_camera};

/// Half-width of a column's window, in σφ (Φ(−6) ≈ 1e-9 goes to the end zones).
const WINDOW: f64 = 6.0;
/// Half-width of a column's window in the pieces' quadrature (Φ(−4.5) ≈ 3.4e-6 goes to each
/// end zone).
const FAST_WINDOW: f64 = 4.5;
/// Radius, in σ, of the disk whose single zone skips the quadrature (mass beyond: 1e-6).
const DISK: f64 = 5.26;
/// Kinks farther than this whitened radius from the mean (u² + z², u in σθ, z the φ offset
/// from the column's conditional mean in its σ) are not breaks of the θ quadrature.
const KINK_R: f64 = 4.0;
/// A piece (or part of one) carrying less Gaussian mass than this takes Simpson's rule on its
/// ends and middle when the columns' shares spread there by at most [`PIECE_TOL`] of its
/// t-width over this mass (no Lobatto nodes, no error estimate beyond that spread).
const SMALL_MASS: f64 = 1e-2;
/// Tolerance of a piece's quadrature: per unit of t-width, on the Lobatto–Simpson difference.
const PIECE_TOL: f64 = 3e-3;
/// Most halvings of a piece.
const MAX_DEPTH: u32 = 8;

/// Reusable buffers of [`ZoneSet::masses`].
#[derive(Debug, Clone, Default)]
pub struct MassWorkspace {
    /// No single-zone shortcut (the tests' unpruned masses).
    exhaustive: bool,
    units: Vec<Vector3<f64>>,
    model: Vec<Vector3<f64>>,
    scratch: ColumnScratch,
    arena: Vec<f64>,
    grid: Option<Box<GridWorkspace>>,
    /// The θ quadrature: adaptive Simpson at [`CONVERGED`] (the tests' reference) instead of
    /// the pieces between kinks.
    converged: bool,
    /// The head position's cell geometry (Delaunay triangles), kept across frames.
    cells: CellGeometry,
    kinks: Vec<Kink>,
    /// Where `kinks` were found (head position, frame).
    kinks_at: Option<(Point3<f64>, TargetFrame)>,
    kink_updates: usize,
    /// The kinks' t, and whether each is a tangency.
    breaks: Vec<(f64, bool)>,
    /// Columns evaluated (a counter for the benchmark).
    columns: usize,
    /// The contour method's buffers and counters (module `zones::contour`).
    contour: ContourScratch,
    /// The columns even where the contours apply (the tests of the columns, the benchmark).
    force_columns: bool,
    breaks_total: usize,
}

impl MassWorkspace {
    /// A workspace whose masses always take the columns (module `zones::columns`), the
    /// contours' fallback: for the benchmark and the tests.
    pub fn columns_only() -> Self {
        Self {
            force_columns: true,
            ..Self::default()
        }
    }

    /// The contour method's counters since the workspace was made: frames it gave, frames it
    /// handed to the columns (unsupported zones or map, a mean near a model-space pole, a
    /// boundary across the chart's seam, a degenerate cell), and boundary points evaluated.
    pub fn contour_counters(&self) -> (usize, [usize; 4], usize) {
        (
            self.contour.frames,
            self.contour.fallbacks,
            self.contour.evaluations,
        )
    }

    /// Frames the contours began with a cell around a model pole (closed through the pole's
    /// line; the contours may still have handed the frame to the columns).
    pub fn contour_pole_frames(&self) -> usize {
        self.contour.pole_frames
    }

    /// The benchmark's counters, since the workspace was made: columns evaluated, frames whose
    /// kinks were found again (a new head position or frame map), and breaks of the θ
    /// quadrature (pieces' ends).
    pub fn counters(&self) -> (usize, usize, usize) {
        (self.columns, self.kink_updates, self.breaks_total)
    }

    /// The columns' chains since the workspace was made: found by gift wrapping, replayed
    /// from the column before, and replayed in part then completed by gift wrapping (module
    /// `zones::column`).
    pub fn chain_counters(&self) -> (usize, usize, usize) {
        (
            self.scratch.walks,
            self.scratch.replays,
            self.scratch.repairs,
        )
    }
}

/// The standard normal CDF, absolute error below 1e-7: `Φ(x) = (1 + erf(x/√2))/2` with
/// Abramowitz & Stegun 7.1.26 for erf (|error| ≤ 1.5e-7).
pub(crate) fn normal_cdf(x: f64) -> f64 {
    let z = x.abs() * std::f64::consts::FRAC_1_SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-z * z).exp();
    if x >= 0.0 {
        0.5 * (1.0 + erf)
    } else {
        0.5 * (1.0 - erf)
    }
}

/// The Lipschitz constant of the map from model to camera directions, and the largest
/// principal σ of `g`.
fn spread(frame: &TargetFrame, g: &AngleGaussian) -> (f64, f64) {
    let lipschitz = match frame {
        TargetFrame::Camera | TargetFrame::Rotated(_) => 1.0,
        // x ↦ Sx/|Sx| on unit vectors: |(I − ŷŷᵀ) S t| / |Sx| ≤ s_max / s_min.
        TargetFrame::Scaled(s) => s.abs().max() / s.abs().min(),
    };
    // The largest principal σ: at most max(σθ, σφ) for independent angles, √(σθ² + σφ²) (the
    // trace's root) otherwise.
    let d = &g.dist;
    let sd_max = if g.rho == 0.0 {
        d.sd_theta.max(d.sd_phi)
    } else {
        d.sd_theta.hypot(d.sd_phi)
    };
    (lipschitz, sd_max)
}

impl ZoneSet {
    /// The probability mass of a predicted distribution in each zone (sums to 1), written into
    /// `out` (length [`ZoneSet::len`]). `head_camera` is the measured head position (apex of
    /// the marker cells), `frame` the map of the model's angle space to the camera frame.
    /// Contour integrals over the cells' boundaries (module `zones::contour`), or where they do
    /// not apply columns with closed-form cell boundaries (module `zones::columns`); zone sets
    /// with polygons take the contours too (module `zones::contour::polygons`), else the
    /// reference grid ([`ZoneSet::masses_reference`]), which distributions wider than σφ = 30°
    /// also take.
    pub fn masses(
        &self,
        d: &GazeDistribution,
        frame: &TargetFrame,
        head_camera: &Point3<f64>,
        work: &mut MassWorkspace,
        out: &mut [f64],
    ) {
        self.masses_of(
            &AngleGaussian::independent(*d),
            frame,
            head_camera,
            work,
            out,
        );
    }

    /// [`ZoneSet::masses`] of a Gaussian of correlated angles (a calibrated prediction:
    /// [`AngleGaussian::of_prediction`]); with `rho = 0` exactly [`ZoneSet::masses`].
    pub fn masses_of(
        &self,
        g: &AngleGaussian,
        frame: &TargetFrame,
        head_camera: &Point3<f64>,
        work: &mut MassWorkspace,
        out: &mut [f64],
    ) {
        let d = &g.dist;
        if WINDOW * d.sd_phi >= 0.95 * PI
            || (self.polygons.is_empty() && self.marker_positions.is_empty())
        {
            self.masses_reference_of(g, frame, head_camera, work, out);
            return;
        }
        if !self.polygons.is_empty() {
            // Polygon zones: the contours, else the reference grid (the columns do not solve
            // the polygons' edges).
            if !work.converged && !work.force_columns {
                self.marker_directions(head_camera, &mut work.units);
                let outcome = contour::masses(
                    self,
                    g,
                    frame,
                    &work.units,
                    spread(frame, g),
                    &mut work.contour,
                    out,
                );
                if work.contour.record(outcome, out) {
                    return;
                }
            }
            self.masses_reference_of(g, frame, head_camera, work, out);
            return;
        }
        out.iter_mut().for_each(|v| *v = 0.0);
        self.marker_directions(head_camera, &mut work.units);
        // The mean's zone and certified margin against the disk's angular radius.
        let (st, ct) = d.theta.sin_cos();
        let (sp, cp) = d.phi.sin_cos();
        let centre = self.classify_with_margin(
            &to_camera(frame, -cp * st, sp, -cp * ct),
            &work.units,
            &self.marker_zone,
        );
        let (lipschitz, sd_max) = spread(frame, g);
        if !work.exhaustive && centre.margin > lipschitz * DISK * sd_max {
            out[centre.zone] = 1.0;
            return;
        }
        if !work.converged && !work.force_columns {
            let outcome = contour::masses(
                self,
                g,
                frame,
                &work.units,
                (lipschitz, sd_max),
                &mut work.contour,
                out,
            );
            if work.contour.record(outcome, out) {
                return;
            }
        }
        let (scale, model) = (
            match frame {
                TargetFrame::Scaled(s) => Some(*s),
                _ => None,
            },
            &mut work.model,
        );
        model.clear();
        let inverse = match frame {
            TargetFrame::Rotated(r) => r.inverse(),
            _ => nalgebra::Rotation3::identity(),
        };
        model.extend(work.units.iter().map(|u| match frame {
            TargetFrame::Camera => *u,
            TargetFrame::Rotated(_) => inverse * u,
            TargetFrame::Scaled(s) => u.component_mul(s),
        }));
        let half = if work.converged { WINDOW } else { FAST_WINDOW };
        let c = Columns {
            zones: self,
            d: *d,
            rho: g.rho,
            model,
            scale,
            beyond: self.elsewhere.unwrap_or(self.road),
            window: (
                (d.phi - half * d.sd_phi).sin_cos(),
                (d.phi + half * d.sd_phi).sin_cos(),
            ),
            half,
            theta_sc: d.theta.sin_cos(),
        };
        let k = self.len();
        if work.converged {
            simpson_all(&c, CONVERGED, k, (&mut work.arena, &mut work.scratch), out);
        } else {
            // The kinks depend on the head position (and the frame's map, for the tangencies):
            // kept for a frame of the same head position and map. (Kept across a head movement
            // of 1 cm they moved the study's masses by up to 1e-2: a stale break misplaces the
            // pieces' marker sets, so this is no tolerance to trade.)
            let moved = work
                .kinks_at
                .as_ref()
                .is_none_or(|(h, f)| h != head_camera || f != frame);
            if moved {
                work.cells.update(&work.units);
                work.cells.kinks(
                    &work.units,
                    &self.marker_zone,
                    self.cutoff_cos,
                    frame,
                    &mut work.kinks,
                );
                work.kinks_at = Some((*head_camera, *frame));
                work.kink_updates += 1;
            }
            breaks_of(g, frame, &work.kinks, &mut work.breaks);
            // The pieces in order, each computing the column at its right end (a break) after
            // its interior ones, so that consecutive columns share their chain (t = 0 and 1
            // carry no weight: zero columns).
            let nb = work.breaks.len();
            let arena = &mut work.arena;
            arena.clear();
            arena.resize((nb + 2) * k, 0.0);
            work.scratch.forget();
            work.columns += nb;
            work.breaks_total += nb;
            // Each break's u, mass coordinate Φ(u) and density dp/dt (t = 0 and 1: none).
            let ends = |t: f64| {
                if t <= 0.0 || t >= 1.0 {
                    return (0.0, if t <= 0.0 { 0.0 } else { 1.0 }, 0.0);
                }
                let u = 2.0 * inverse_normal_cdf(t);
                (u, normal_cdf(u), 2.0 * (-0.375 * u * u).exp())
            };
            let mut prev = (0.0, false, ends(0.0));
            for i in 0..=nb {
                let (b, tangent) = work.breaks.get(i).copied().unwrap_or((1.0, false));
                let here = ends(b);
                if b > prev.0 {
                    let p = Piece {
                        a: prev.0,
                        w: b - prev.0,
                        ends: (prev.1, tangent),
                    };
                    let end = |at: usize, s: f64, (u, mass, density): (f64, f64, f64)| End {
                        at,
                        u,
                        mass,
                        weight: density * p.w * p.x(s).1,
                    };
                    work.columns += lobatto(
                        &c,
                        &p,
                        (0.0, 1.0),
                        (end(i * k, 0.0, prev.2), end((i + 1) * k, 1.0, here), i < nb),
                        0,
                        &mut work.scratch,
                        arena,
                        k,
                        out,
                    );
                } else if i < nb {
                    c.column_replayed(
                        here.0,
                        &mut work.scratch,
                        &mut arena[(i + 1) * k..(i + 2) * k],
                    );
                }
                prev = (b, tangent, here);
            }
        }
        // Richardson's correction can leave a zone a rounding below zero.
        out.iter_mut().for_each(|v| *v = v.max(0.0));
        let s: f64 = out.iter().sum();
        out.iter_mut().for_each(|v| *v /= s);
    }

    /// [`ZoneSet::masses_of`] with the θ quadrature converged (adaptive Simpson at 1e-9 over
    /// the dyadic nodes, no single-zone shortcut): the reference of the pieces' error, in the
    /// tests and the benchmark (milliseconds per frame).
    pub fn masses_converged_of(
        &self,
        g: &AngleGaussian,
        frame: &TargetFrame,
        head_camera: &Point3<f64>,
        work: &mut MassWorkspace,
        out: &mut [f64],
    ) {
        let saved = (work.converged, work.exhaustive);
        (work.converged, work.exhaustive) = (true, true);
        self.masses_of(g, frame, head_camera, work, out);
        (work.converged, work.exhaustive) = saved;
    }

    /// The zone masses by the reference adaptive grid of the normalized square (the reference
    /// of [`ZoneSet::masses`]' tests, and the method of zone sets with polygons). Sums to 1.
    pub fn masses_reference(
        &self,
        d: &GazeDistribution,
        frame: &TargetFrame,
        head_camera: &Point3<f64>,
        work: &mut MassWorkspace,
        out: &mut [f64],
    ) {
        self.masses_reference_of(
            &AngleGaussian::independent(*d),
            frame,
            head_camera,
            work,
            out,
        );
    }

    /// [`ZoneSet::masses_reference`] of a Gaussian of correlated angles.
    pub fn masses_reference_of(
        &self,
        g: &AngleGaussian,
        frame: &TargetFrame,
        head_camera: &Point3<f64>,
        work: &mut MassWorkspace,
        out: &mut [f64],
    ) {
        let grid = work.grid.get_or_insert_with(Box::default);
        self.masses_grid(g, frame, head_camera, grid, out);
    }
}

/// The kinks' positions `t = Φ(u/2)` in the θ quadrature of the Gaussian `g` (sorted, with
/// their tangency flags): each kink (camera frame) in model angles, kept where it lies within the whitened radius [`KINK_R`] (u in σθ, the φ
/// offset from its column's conditional mean in that column's σ), in both of its
/// representations (θ, φ) and (θ ± π, ±π − φ) (a column's window may run over the pole).
fn breaks_of(g: &AngleGaussian, frame: &TargetFrame, kinks: &[Kink], out: &mut Vec<(f64, bool)>) {
    out.clear();
    let d = &g.dist;
    // A point within the whitened radius is within |Δθ| + |Δφ| ≤ R (σθ + 1.42 σφ) of the
    // mean's direction in model space (|Δφ| ≤ R (σφ√(1 − ρ²) + |ρ|σφ)), in either
    // representation: a dot product rejects the others before their angles are taken.
    let reach = KINK_R * (d.sd_theta + 1.42 * d.sd_phi);
    let near = if reach < PI { reach.cos() } else { -2.0 };
    let (st, ct) = d.theta.sin_cos();
    let (sp, cp) = d.phi.sin_cos();
    let mean = Vector3::new(-cp * st, sp, -cp * ct);
    let inverse = match frame {
        TargetFrame::Rotated(r) => r.inverse(),
        _ => nalgebra::Rotation3::identity(),
    };
    let sd_cond = d.sd_phi * (1.0 - g.rho * g.rho).sqrt();
    for (p, tangent) in kinks {
        let m = match frame {
            TargetFrame::Camera => *p,
            TargetFrame::Rotated(_) => inverse * p,
            TargetFrame::Scaled(s) => p.component_div(s),
        };
        if m.dot(&mean) < near * m.norm() {
            continue;
        }
        // (Within 1e-9 rad: a kink only places a break.)
        let theta = atan2_fast(-m.x, -m.z);
        let phi = atan2_fast(m.y, (m.x * m.x + m.z * m.z).sqrt());
        let other = if phi >= 0.0 { PI - phi } else { -PI - phi };
        for (t, f) in [(theta, phi), (theta + PI, other)] {
            let dt = t - d.theta;
            let dt = dt - 2.0 * PI * (dt / (2.0 * PI)).round();
            let u = dt / d.sd_theta;
            let mean = d.phi + g.rho * d.sd_phi * u;
            let z = (f - mean) / sd_cond;
            if u * u + z * z <= KINK_R * KINK_R {
                out.push((normal_cdf(0.5 * u), *tangent));
            }
        }
    }
    out.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
    // Kinks closer than 1e-9 in t are one (a tangency if either is).
    out.dedup_by(|b, a| {
        if b.0 - a.0 < 1e-9 {
            a.1 |= b.1;
            true
        } else {
            false
        }
    });
}

/// The interior nodes of five-point Gauss–Lobatto on [0, 1] (`½ ∓ √21/14`, `½`; the ends are
/// the other two) and the five weights (1/20, 49/180, 16/45, 49/180, 1/20).
const LOBATTO_X: [f64; 3] = [
    0.5 - 0.327_326_835_353_988_54,
    0.5,
    0.5 + 0.327_326_835_353_988_54,
];
const LOBATTO_W: [f64; 5] = [
    1.0 / 20.0,
    49.0 / 180.0,
    16.0 / 45.0,
    49.0 / 180.0,
    1.0 / 20.0,
];

/// One smooth piece `[a, a + w]` of t between kinks, in `s ∈ [0, 1]` under `t = a + w x(s)`:
/// x clusters the nodes at a tangency end (`x = s²`, `1 − (1 − s)²`, or `3s² − 2s³` for
/// both), where the square-root onset of a cut-off arc becomes smooth in s.
#[derive(Debug, Clone, Copy)]
struct Piece {
    a: f64,
    w: f64,
    ends: (bool, bool),
}

impl Piece {
    /// x(s) and x'(s).
    fn x(&self, s: f64) -> (f64, f64) {
        match self.ends {
            (false, false) => (s, 1.0),
            (true, false) => (s * s, 2.0 * s),
            (false, true) => (1.0 - (1.0 - s) * (1.0 - s), 2.0 * (1.0 - s)),
            (true, true) => (s * s * (3.0 - 2.0 * s), 6.0 * s * (1.0 - s)),
        }
    }

    /// The column's u at s and the weight of its masses in s: `dp/dt · w · x'(s)` (0 where
    /// t is 0 or 1, or x' is 0).
    fn at(&self, s: f64) -> (f64, f64) {
        let (x, dx) = self.x(s);
        let t = self.a + self.w * x;
        if t <= 0.0 || t >= 1.0 || dx == 0.0 {
            return (0.0, 0.0);
        }
        let u = 2.0 * inverse_normal_cdf(t);
        (u, 2.0 * (-0.375 * u * u).exp() * self.w * dx)
    }
}

/// The column (unweighted) at s of a piece into `out` (its chain replayed where it can be);
/// zeros where its weight is 0. Returns its u and weight.
fn column_at(
    c: &Columns<'_>,
    p: &Piece,
    s: f64,
    q: &mut ColumnScratch,
    out: &mut [f64],
) -> (f64, f64) {
    let (u, g) = p.at(s);
    if g == 0.0 {
        out.iter_mut().for_each(|v| *v = 0.0);
    } else {
        c.column_replayed(u, q, out);
    }
    (u, g)
}

/// One end of an interval of [`lobatto`]: the offset of its (unweighted) column in the arena,
/// its u, its mass coordinate Φ(u) and its weight in s.
#[derive(Debug, Clone, Copy)]
struct End {
    at: usize,
    u: f64,
    mass: f64,
    weight: f64,
}

/// Adaptive five-point Gauss–Lobatto on `[s0, s1]` of a piece, whose end columns (unweighted)
/// are in `arena` (k values each; the right one is computed here, after the interior ones,
/// when `ends.2` says so): the interval is accepted when the difference to Simpson's rule on
/// its ends and middle (an estimate of Simpson's error, far above Lobatto's own on a smooth
/// piece) is below [`PIECE_TOL`] times its t-width in every zone, else halved (sharing the
/// middle column). An interval of less than [`SMALL_MASS`] first takes its middle column and
/// Simpson's rule alone if the shares of the three columns spread by less than that tolerance
/// over its mass. Adds the masses to `out`; returns the columns taken.
#[allow(clippy::too_many_arguments)]
fn lobatto(
    c: &Columns<'_>,
    p: &Piece,
    (s0, s1): (f64, f64),
    (e0, e1, pending): (End, End, bool),
    depth: u32,
    q: &mut ColumnScratch,
    arena: &mut Vec<f64>,
    k: usize,
    out: &mut [f64],
) -> usize {
    let m = arena.len();
    let h = s1 - s0;
    let width = p.w * (p.x(s1).0 - p.x(s0).0);
    arena.resize(m + 3 * k, 0.0);
    let mut g = [e0.weight, 0.0, 0.0, 0.0, e1.weight];
    let mass = e1.mass - e0.mass;
    // The interior columns in order, then the right end (consecutive columns share their
    // chain); a piece of little mass takes the middle one first.
    let (mut u_mid, mut done) = (0.0, [false; 3]);
    if mass < SMALL_MASS {
        let (u, w) = column_at(c, p, s0 + 0.5 * h, q, &mut arena[m + k..m + 2 * k]);
        (u_mid, g[2], done[1]) = (u, w, true);
        if pending {
            c.column_replayed(e1.u, q, &mut arena[e1.at..e1.at + k]);
        }
        // Simpson's rule on the ends and the middle, where the columns' shares barely change
        // across them: the piece's mass times their largest spread within the tolerance. (A
        // zone filling the columns on one side of a kink and none on the other, whole columns
        // of a cell beside a boundary nearly along them, lost half of a small piece's mass to
        // Simpson's rule alone.) Else the interval goes on as any other.
        let nodes = [(e0.at, e0.weight), (m + k, g[2]), (e1.at, e1.weight)];
        let mut spread = 0.0f64;
        for z in 0..k {
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for &(at, w) in &nodes {
                if w > 0.0 {
                    lo = lo.min(arena[at + z]);
                    hi = hi.max(arena[at + z]);
                }
            }
            spread = spread.max(hi - lo);
        }
        if mass * spread <= PIECE_TOL * width || depth >= MAX_DEPTH {
            for (z, o) in out.iter_mut().enumerate() {
                *o += h / 6.0
                    * (e0.weight * arena[e0.at + z]
                        + 4.0 * g[2] * arena[m + k + z]
                        + e1.weight * arena[e1.at + z]);
            }
            arena.truncate(m);
            return 1;
        }
    }
    for (i, x) in LOBATTO_X.iter().enumerate() {
        if done[i] {
            continue;
        }
        let (u, w) = column_at(c, p, s0 + h * x, q, &mut arena[m + i * k..m + (i + 1) * k]);
        g[i + 1] = w;
        if i == 1 {
            u_mid = u;
        }
    }
    if pending && mass >= SMALL_MASS {
        c.column_replayed(e1.u, q, &mut arena[e1.at..e1.at + k]);
    }
    let offsets = [e0.at, m, m + k, m + 2 * k, e1.at];
    let mut err = 0.0f64;
    for z in 0..k {
        let f = |i: usize| arena[offsets[i] + z] * g[i];
        let lobatto: f64 = (0..5).map(|i| LOBATTO_W[i] * f(i)).sum::<f64>() * h;
        let simpson = h / 6.0 * (f(0) + 4.0 * f(2) + f(4));
        err = err.max((lobatto - simpson).abs());
    }
    let mut taken = 3;
    if err <= PIECE_TOL * width || depth >= MAX_DEPTH {
        for (z, o) in out.iter_mut().enumerate() {
            let f = |i: usize| arena[offsets[i] + z] * g[i];
            *o += (0..5).map(|i| LOBATTO_W[i] * f(i)).sum::<f64>() * h;
        }
    } else {
        let mid = 0.5 * (s0 + s1);
        let t = p.a + p.w * p.x(mid).0;
        let em = End {
            at: m + k,
            u: u_mid,
            mass: if t <= 0.0 {
                0.0
            } else if t >= 1.0 {
                1.0
            } else {
                normal_cdf(u_mid)
            },
            weight: g[2],
        };
        taken += lobatto(
            c,
            p,
            (s0, mid),
            (e0, em, false),
            depth + 1,
            q,
            arena,
            k,
            out,
        );
        taken += lobatto(
            c,
            p,
            (mid, s1),
            (em, e1, false),
            depth + 1,
            q,
            arena,
            k,
            out,
        );
    }
    arena.truncate(m);
    taken
}

/// The standard normal quantile Φ⁻¹(p) (±∞ at 0 and 1): Acklam's rational approximations
/// (relative error below 1.2e-9; the nodes' weights `dp/dt` are exact at the u it gives, so
/// its error only moves nodes).
pub(crate) fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    const LOW: f64 = 0.024_25;
    if p <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if p >= 1.0 {
        return f64::INFINITY;
    }
    let tail = |p: f64| {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < LOW {
        tail(p)
    } else if p > 1.0 - LOW {
        -tail(1.0 - p)
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::zones::converged::nodes;
    use gazemap_study::Config;
    use gazemap_study::simulator::car::Car;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn the_normal_cdf_matches_pinned_values() {
        // Φ at 0, ±1, ±2, 3 (scipy.stats.norm.cdf, 16 digits).
        for (x, p) in [
            (0.0, 0.5),
            (1.0, 0.841_344_746_068_542_9),
            (-1.0, 0.158_655_253_931_457_05),
            (2.0, 0.977_249_868_051_820_8),
            (-2.0, 0.022_750_131_948_179_195),
            (3.0, 0.998_650_101_968_369_9),
        ] {
            assert!(
                (normal_cdf(x) - p).abs() < 1.5e-7,
                "Φ({x}) = {}",
                normal_cdf(x)
            );
        }
        // The nodes' weights integrate to the Gaussian's mass (trapezoid rule in t).
        let n = nodes();
        let total: f64 = n.iter().map(|(_, w)| w).sum::<f64>() / (n.len() - 1) as f64;
        assert!((total - 1.0).abs() < 1e-6, "{total}");
    }

    #[test]
    fn the_normal_quantile_and_the_lobatto_rule_match_references() {
        // Φ⁻¹ at p (Python 3's statistics.NormalDist().inv_cdf, Wichura's AS 241, 16 digits),
        // through both tails and the centre of Acklam's approximation.
        for (p, x) in [
            (1e-9, -5.997_807_015_007_686_5),
            (1e-4, -3.719_016_485_455_68),
            (0.01, -2.326_347_874_040_840_8),
            (0.024_25, -1.972_961_051_311_884_5),
            (0.3, -0.524_400_512_708_040_7),
            (0.5, 0.0),
            (0.9, 1.281_551_565_544_600_8),
            (0.999, 3.090_232_306_167_813),
        ] {
            let q = inverse_normal_cdf(p);
            assert!((q - x).abs() <= 2e-9 * x.abs().max(1.0), "Φ⁻¹({p}) = {q}");
        }
        // Five-point Lobatto on [0, 1] integrates x^n exactly up to n = 7 (and not 8).
        let nodes = [0.0, LOBATTO_X[0], LOBATTO_X[1], LOBATTO_X[2], 1.0];
        for n in 0..=8 {
            let q: f64 = (0..5).map(|i| LOBATTO_W[i] * nodes[i].powi(n)).sum();
            let exact = 1.0 / (n + 1) as f64;
            if n <= 7 {
                assert!((q - exact).abs() < 1e-14, "x^{n}: {q}");
            } else {
                assert!((q - exact).abs() > 1e-6, "x^{n}: {q}");
            }
        }
    }

    #[test]
    fn the_pieces_agree_with_the_converged_columns() {
        // Random Gaussians (σ 2°–12°, means within 15° of a random marker, ρ up to ±0.6) at
        // random head positions in the three kinds of frame: the pieces between kinks agree
        // with the columns integrated to 1e-9 within 1e-3 (the accuracy kept from the adaptive
        // version; on the study's frames the largest error is 7.9e-4, BENCHMARKS.md).
        let markers = Car::new(&Config::default().car).unwrap().markers().clone();
        let zones = ZoneSet::from_markers(&markers).unwrap();
        let ids: Vec<u32> = markers.iter().map(|m| m.id).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut work = MassWorkspace::default();
        let (mut a, mut b) = (vec![0.0; zones.len()], vec![0.0; zones.len()]);
        let angles = |d: Vector3<f64>| ((-d.x).atan2(-d.z), d.y.asin());
        let mut worst = 0.0f64;
        for case in 0..36 {
            let head = Point3::new(
                rng.random_range(-0.05..0.05),
                rng.random_range(0.0..0.1),
                rng.random_range(0.65..0.85),
            );
            let frame = match case % 3 {
                0 => TargetFrame::Camera,
                1 => TargetFrame::Rotated(nalgebra::Rotation3::from_euler_angles(0.05, -0.1, 0.02)),
                _ => TargetFrame::Scaled(Vector3::new(0.45, 0.2, 0.25)),
            };
            let id = ids[rng.random_range(0..ids.len())];
            let dir = (markers.get(id).unwrap().position_m - head).normalize();
            // The marker's direction in model space.
            let m = match &frame {
                TargetFrame::Camera => dir,
                TargetFrame::Rotated(r) => r.inverse() * dir,
                TargetFrame::Scaled(s) => dir.component_div(s).normalize(),
            };
            let (t, p) = angles(m);
            let g = AngleGaussian {
                dist: GazeDistribution {
                    theta: t + rng.random_range(-15f64..15.0).to_radians(),
                    phi: p + rng.random_range(-15f64..15.0).to_radians(),
                    sd_theta: rng.random_range(2f64..12.0).to_radians(),
                    sd_phi: rng.random_range(2f64..12.0).to_radians(),
                },
                rho: if case % 2 == 0 {
                    0.0
                } else {
                    rng.random_range(-0.6..0.6)
                },
            };
            zones.masses_of(&g, &frame, &head, &mut work, &mut a);
            zones.masses_converged_of(&g, &frame, &head, &mut work, &mut b);
            assert!((a.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            for (x, y) in a.iter().zip(&b) {
                worst = worst.max((x - y).abs());
                assert!(
                    (x - y).abs() < 1e-3,
                    "{g:?} {frame:?} {head:?}: {a:?} vs {b:?}"
                );
            }
        }
        eprintln!("largest difference pieces − converged: {worst:.2e}");
        assert!(worst > 0.0, "the methods are distinct");
    }

    #[test]
    fn a_replayed_chain_gives_the_walks_masses() {
        // The pieces with each column's chain replayed from the column before (and verified)
        // equal the pieces with gift wrapping in every column, to rounding: on the study's car
        // (random Gaussians, head positions and the three kinds of frame, as above), and on a
        // degenerate car, a square lattice of markers of alternating groups (four markers on
        // one circle at every cell's centre: Voronoi vertices of four cells) seen from a head
        // level with its middle row (those markers' q on one line), with means on the
        // lattice's vertices, edges and rows.
        let study = Car::new(&Config::default().car).unwrap().markers().clone();
        let groups = [
            gazemap_formats::MarkerGroup::Windshield,
            gazemap_formats::MarkerGroup::Mirror,
            gazemap_formats::MarkerGroup::Radio,
        ];
        let mut id = 0;
        let lattice = gazemap_formats::MarkerSet::new(
            (0..5)
                .flat_map(|r| (0..5).map(move |c| (r, c)))
                .map(|(r, c)| {
                    id += 1;
                    gazemap_formats::Marker {
                        id,
                        name: format!("m{id}"),
                        group: groups[(r + c) % 3],
                        position_m: Point3::new(-0.4 + 0.2 * c as f64, -0.4 + 0.2 * r as f64, 1.0),
                        sigma_m: None,
                        table_group: None,
                    }
                })
                .collect::<Vec<_>>(),
        )
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let (mut replays, mut cases) = (0, 0);
        for (set, degenerate) in [(&study, false), (&lattice, true)] {
            let zones = ZoneSet::from_markers(set).unwrap();
            let ids: Vec<u32> = set.iter().map(|m| m.id).collect();
            let mut work = MassWorkspace::columns_only();
            let mut walked = MassWorkspace::columns_only();
            walked.scratch.no_replay = true;
            let (mut a, mut b) = (vec![0.0; zones.len()], vec![0.0; zones.len()]);
            for case in 0..40 {
                let head = if degenerate {
                    Point3::origin()
                } else {
                    Point3::new(
                        rng.random_range(-0.05..0.05),
                        rng.random_range(0.0..0.1),
                        rng.random_range(0.65..0.85),
                    )
                };
                let frame = match case % 3 {
                    0 => TargetFrame::Camera,
                    1 => TargetFrame::Rotated(nalgebra::Rotation3::from_euler_angles(
                        0.05, -0.1, 0.02,
                    )),
                    _ => TargetFrame::Scaled(Vector3::new(0.45, 0.2, 0.25)),
                };
                let model = |dir: Vector3<f64>| {
                    let m = match &frame {
                        TargetFrame::Camera => dir,
                        TargetFrame::Rotated(r) => r.inverse() * dir,
                        TargetFrame::Scaled(s) => dir.component_div(s).normalize(),
                    };
                    ((-m.x).atan2(-m.z), m.y.asin())
                };
                let (theta, phi) = if degenerate && case % 2 == 0 {
                    // A lattice vertex, cell centre or edge midpoint (in the camera frame).
                    let x = -0.4 + 0.1 * rng.random_range(0..9) as f64;
                    let y = -0.4 + 0.1 * rng.random_range(0..9) as f64;
                    model(Vector3::new(x, y, 1.0).normalize())
                } else {
                    let id = ids[rng.random_range(0..ids.len())];
                    let (t, p) = model((set.get(id).unwrap().position_m - head).normalize());
                    (
                        t + rng.random_range(-15f64..15.0).to_radians(),
                        p + rng.random_range(-15f64..15.0).to_radians(),
                    )
                };
                let g = AngleGaussian {
                    dist: GazeDistribution {
                        theta,
                        phi,
                        sd_theta: rng.random_range(2f64..12.0).to_radians(),
                        sd_phi: rng.random_range(2f64..12.0).to_radians(),
                    },
                    rho: if case % 4 == 1 {
                        rng.random_range(-0.6..0.6)
                    } else {
                        0.0
                    },
                };
                zones.masses_of(&g, &frame, &head, &mut work, &mut a);
                zones.masses_of(&g, &frame, &head, &mut walked, &mut b);
                for (x, y) in a.iter().zip(&b) {
                    assert!((x - y).abs() < 1e-12, "{g:?} {frame:?}: {a:?} vs {b:?}");
                }
                cases += 1;
            }
            let (walks, replayed, repaired) = work.chain_counters();
            assert_eq!(walked.chain_counters().1 + walked.chain_counters().2, 0);
            // The chains' new first vertices (the window's start past a tie) taken from the
            // chain before, not wrapped again.
            assert!(
                replayed > walks && repaired > 0 && work.scratch.restarts > walks,
                "{walks} walks, {replayed} replays, {repaired} repairs, {} restarts",
                work.scratch.restarts
            );
            replays += replayed;
        }
        assert!(cases == 80 && replays > 0);
    }

    #[test]
    fn two_and_three_markers_have_their_kinks() {
        // Zone sets of 2 and 3 markers (no Delaunay triangle, and one): the cut-off points on
        // their bisectors are still breaks, and the pieces agree with the converged columns.
        let all = Car::new(&Config::default().car).unwrap().markers().clone();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let head = Point3::new(0.0, 0.05, 0.75);
        for ids in [vec![1u32, 2], vec![1, 14, 19]] {
            let set =
                gazemap_formats::MarkerSet::new(ids.iter().map(|&i| all.get(i).unwrap().clone()))
                    .unwrap();
            let zones = ZoneSet::from_markers(&set).unwrap();
            let mut work = MassWorkspace::default();
            let (mut a, mut b) = (vec![0.0; zones.len()], vec![0.0; zones.len()]);
            let dir = (all.get(ids[0]).unwrap().position_m - head).normalize();
            let (t, p) = ((-dir.x).atan2(-dir.z), dir.y.asin());
            for _ in 0..6 {
                let g = AngleGaussian::independent(GazeDistribution {
                    theta: t + rng.random_range(-15f64..15.0).to_radians(),
                    phi: p + rng.random_range(-15f64..15.0).to_radians(),
                    sd_theta: rng.random_range(3f64..10.0).to_radians(),
                    sd_phi: rng.random_range(3f64..10.0).to_radians(),
                });
                zones.masses_of(&g, &TargetFrame::Camera, &head, &mut work, &mut a);
                zones.masses_converged_of(&g, &TargetFrame::Camera, &head, &mut work, &mut b);
                for (x, y) in a.iter().zip(&b) {
                    assert!((x - y).abs() < 1e-3, "{ids:?} {g:?}: {a:?} vs {b:?}");
                }
            }
            let mut kinks = Vec::new();
            let mut units = Vec::new();
            zones.marker_directions(&head, &mut units);
            work.cells.update(&units);
            work.cells.kinks(
                &units,
                &zones.marker_zone,
                zones.cutoff_cos,
                &TargetFrame::Camera,
                &mut kinks,
            );
            assert!(
                kinks.iter().any(|k| !k.1),
                "{ids:?}: no cut-off point on a bisector"
            );
        }
    }

    #[test]
    fn the_cached_triangulation_is_the_delaunay_one() {
        // After small head movements the kept triangles still pass as Delaunay only when they
        // are: the vertices from the cache equal a fresh search's.
        let markers = Car::new(&Config::default().car).unwrap().markers().clone();
        let zones = ZoneSet::from_markers(&markers).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut cached = CellGeometry::default();
        let mut units = Vec::new();
        let (mut a, mut b) = (Vec::new(), Vec::new());
        let (mut last, mut changes) = (Vec::new(), 0usize);
        let mut head = Point3::new(0.0, 0.05, 0.75);
        for step in 0..60 {
            // Millimetres of movement, and every tenth step a jump of centimetres.
            let r = if step % 10 == 9 { 0.08 } else { 0.003 };
            head += Vector3::new(
                rng.random_range(-r..r),
                rng.random_range(-r..r),
                rng.random_range(-r..r),
            );
            zones.marker_directions(&head, &mut units);
            cached.update(&units);
            let mut fresh = CellGeometry::default();
            fresh.update(&units);
            assert_eq!(cached.triangle_count(), 2 * units.len() - 4);
            cached.kinks(
                &units,
                &zones.marker_zone,
                zones.cutoff_cos,
                &TargetFrame::Camera,
                &mut a,
            );
            fresh.kinks(
                &units,
                &zones.marker_zone,
                zones.cutoff_cos,
                &TargetFrame::Camera,
                &mut b,
            );
            let key = |v: &Vec<Kink>| {
                let mut k: Vec<[i64; 4]> = v
                    .iter()
                    .map(|(p, t)| {
                        let r = |x: f64| (x * 1e9).round() as i64;
                        [r(p.x), r(p.y), r(p.z), i64::from(*t)]
                    })
                    .collect();
                k.sort_unstable();
                k
            };
            assert_eq!(key(&a), key(&b));
            let mut now = cached.triangles().to_vec();
            now.iter_mut().for_each(|t| t.sort_unstable());
            now.sort_unstable();
            changes += usize::from(step > 0 && now != last);
            last = now;
        }
        // The jumps changed the triangulation; the cache followed by edge flips or searches,
        // never searching at every step.
        assert!(changes >= 1, "the triangulation never changed");
        assert!(
            cached.searches >= 1 && cached.searches < 60,
            "{}",
            cached.searches
        );
    }

    #[test]
    fn the_single_zone_shortcut_changes_no_mass() {
        // Narrow distributions (σ 0.5°–3°, where the shortcut fires) at random markers and head
        // positions, plus a mean on a cell boundary and one spanning three zones (where it must
        // not): the masses with the shortcut equal those without it to the tail it ignores
        // (1e-6) plus the quadrature's tolerance.
        let markers = Car::new(&Config::default().car).unwrap().markers().clone();
        let zones = ZoneSet::from_markers(&markers).unwrap();
        let ids: Vec<u32> = markers.iter().map(|m| m.id).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut work = MassWorkspace::default();
        let (mut a, mut b) = (vec![0.0; zones.len()], vec![0.0; zones.len()]);
        let angles = |d: Vector3<f64>| ((-d.x).atan2(-d.z), d.y.asin());
        let head = Point3::new(0.0, 0.05, 0.75);
        let dir = |id: u32| (markers.get(id).unwrap().position_m - head).normalize();
        let mut cases = Vec::new();
        for _ in 0..200 {
            let id = ids[rng.random_range(0..ids.len())];
            let (t, p) = angles(dir(id));
            let sd = rng.random_range(0.5f64..3.0).to_radians();
            cases.push(GazeDistribution {
                theta: t + rng.random_range(-4f64..4.0).to_radians(),
                phi: p + rng.random_range(-4f64..4.0).to_radians(),
                sd_theta: sd,
                sd_phi: sd * rng.random_range(0.5..2.0),
            });
        }
        // A mean on the boundary of the road (marker 1) and the left mirror (14), found by
        // bisection between them; and the centroid of a road marker, the speedometer and the
        // radio (7, 19, 20), wide enough to span the three zones.
        let mut units = Vec::new();
        zones.marker_directions(&head, &mut units);
        let (road, mirror) = (angles(dir(1)), angles(dir(14)));
        let at = |t: f64| {
            (
                road.0 + t * (mirror.0 - road.0),
                road.1 + t * (mirror.1 - road.1),
            )
        };
        let zone =
            |(t, p): (f64, f64)| zones.classify_model_angles(t, p, &TargetFrame::Camera, &units);
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..50 {
            let mid = 0.5 * (lo + hi);
            if zone(at(mid)) == zone(at(0.0)) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let (theta, phi) = at(lo);
        cases.push(GazeDistribution {
            theta,
            phi,
            sd_theta: 0.02,
            sd_phi: 0.02,
        });
        let three: Vec<(f64, f64)> = [7, 19, 20].iter().map(|&i| angles(dir(i))).collect();
        cases.push(GazeDistribution {
            theta: three.iter().map(|a| a.0).sum::<f64>() / 3.0,
            phi: three.iter().map(|a| a.1).sum::<f64>() / 3.0,
            sd_theta: 0.15,
            sd_phi: 0.15,
        });
        let mut fired = 0;
        for (i, d) in cases.iter().enumerate() {
            let frame = if i % 2 == 0 {
                TargetFrame::Camera
            } else {
                TargetFrame::Rotated(nalgebra::Rotation3::from_euler_angles(0.05, -0.1, 0.02))
            };
            work.exhaustive = false;
            zones.masses(d, &frame, &head, &mut work, &mut a);
            work.exhaustive = true;
            zones.masses(d, &frame, &head, &mut work, &mut b);
            if a.contains(&1.0) {
                fired += 1;
            }
            for (x, y) in a.iter().zip(&b) {
                assert!((x - y).abs() < 1e-4, "{d:?}: {a:?} vs {b:?}");
            }
        }
        work.exhaustive = false;
        for (d, spans) in cases[cases.len() - 2..].iter().zip([2, 3]) {
            zones.masses(d, &TargetFrame::Camera, &head, &mut work, &mut a);
            assert!(
                a.iter().filter(|&&m| m > 0.01).count() >= spans,
                "{d:?}: {a:?}"
            );
        }
        assert!(fired >= 20, "the shortcut fired {fired} times");
    }

    #[test]
    fn a_zone_filling_the_columns_up_to_a_kink_keeps_its_mass() {
        // At cut-offs of 30° and 45° in an Eq. 1 frame the left mirror's cell fills whole
        // columns (every φ of the window) in the tail of θ, up to the kink where it ends: the
        // tail piece before that break carries under 1 % of the mass, and Simpson's rule on
        // its ends and middle gave the mirror 0.0039 against 0.0073 (the converged columns and
        // 1e6 samples, `tests/contour.rs`). The columns themselves are right: their integral
        // on 2 000 midpoints in t agrees with the converged reference; the pieces now agree
        // within 1e-4.
        let markers = Car::new(&Config::default().car).unwrap().markers().clone();
        let mut zones = ZoneSet::from_markers(&markers).unwrap();
        let g = AngleGaussian::independent(GazeDistribution {
            theta: -0.2756498100610633,
            phi: 0.47892651381511653,
            sd_theta: 0.20718884367028087,
            sd_phi: 0.13450403226184596,
        });
        let s = Vector3::new(0.45, 0.2, 0.25);
        let frame = TargetFrame::Scaled(s);
        let head = Point3::new(
            -0.002706383430822565,
            0.000124194730941651,
            0.7776070511395498,
        );
        let k = zones.len();
        let mirror = zones.marker_zone[markers.iter().position(|m| m.id == 14).unwrap()];
        for cutoff in [30f64, 45.0] {
            zones.cutoff_cos = cutoff.to_radians().cos();
            let (mut a, mut b, mut dense) = (vec![0.0; k], vec![0.0; k], vec![0.0; k]);
            zones.masses_of(
                &g,
                &frame,
                &head,
                &mut MassWorkspace::columns_only(),
                &mut a,
            );
            let mut work = MassWorkspace::default();
            zones.masses_converged_of(&g, &frame, &head, &mut work, &mut b);
            let mut units = Vec::new();
            zones.marker_directions(&head, &mut units);
            let model: Vec<Vector3<f64>> = units.iter().map(|u| u.component_mul(&s)).collect();
            let d = g.dist;
            let c = Columns {
                zones: &zones,
                d,
                rho: 0.0,
                model: &model,
                scale: Some(s),
                beyond: zones.elsewhere.unwrap_or(zones.road),
                window: (
                    (d.phi - FAST_WINDOW * d.sd_phi).sin_cos(),
                    (d.phi + FAST_WINDOW * d.sd_phi).sin_cos(),
                ),
                half: FAST_WINDOW,
                theta_sc: d.theta.sin_cos(),
            };
            let (mut column, mut scratch) = (vec![0.0; k], ColumnScratch::default());
            let n = 2000;
            for i in 0..n {
                let u = 2.0 * inverse_normal_cdf((i as f64 + 0.5) / n as f64);
                c.column(u, &mut scratch, &mut column);
                let w = 2.0 * (-0.375 * u * u).exp() / n as f64;
                dense.iter_mut().zip(&column).for_each(|(o, x)| *o += w * x);
            }
            assert!((b[mirror] - 0.00733).abs() < 1e-4, "{cutoff}°: {b:?}");
            for z in 0..k {
                assert!(
                    (dense[z] - b[z]).abs() < 1e-4,
                    "{cutoff}°: {dense:?} vs {b:?}"
                );
                assert!((a[z] - b[z]).abs() < 1e-4, "{cutoff}°: {a:?} vs {b:?}");
            }
        }
    }
}
