//! The reference zone-mass quadrature ([`ZoneSet::masses_reference`]; the first method, about
//! 1.3 ms per frame, before the column method of `super::columns`): kept as the reference of the
//! tests and as the fallback of zone sets with polygons where the contours do not apply; and
//! the midpoint lattice ([`ZoneSet::masses_lattice_of`]) that checks every method.
//!
//! In the normalized coordinates `u = (θ − μθ)/σθ`, `v = (φ − μφ)/σφ` the square `[−4.5, 4.5]²`
//! is cut into 12 × 12 cells whose weights are exact products of normal probabilities (the
//! outer cells reach to infinity, so the weights sum to 1 exactly). A cell gives its whole
//! weight to its corners' zone only when that is certain for marker cells: each corner's margin
//! is larger than half the cell's diagonal, so a zone reaching into a cell between its corners
//! is never missed (corners alone missed up to 2e-3 of mass at σ = 6°). Other cells are split
//! in four, down to 4 levels (cells of 0.047 σ), where the weight is shared among the corners'
//! zones. For zone sets with polygons uniform corners are taken as a uniform cell.

use std::f64::consts::PI;
use std::sync::OnceLock;

use gazemap_study::GazeDistribution;
use gazemap_study::model::TargetFrame;
use nalgebra::{Point3, Vector3};

use super::{AngleGaussian, Classified, ZoneSet, to_camera};

impl ZoneSet {
    /// The zone masses by the adaptive grid (see the module's paragraph).
    pub(super) fn masses_grid(
        &self,
        d: &AngleGaussian,
        frame: &TargetFrame,
        head_camera: &Point3<f64>,
        work: &mut GridWorkspace,
        out: &mut [f64],
    ) {
        out.iter_mut().for_each(|v| *v = 0.0);
        work.begin(self, d, frame, head_camera);
        for i in 0..COARSE {
            for j in 0..COARSE {
                self.cell(work, 0, i, j, out);
            }
        }
        // Rounding: make the sum exactly 1.
        let s: f64 = out.iter().sum();
        out.iter_mut().for_each(|v| *v /= s);
    }

    fn cell(&self, w: &mut GridWorkspace, level: usize, i: usize, j: usize, out: &mut [f64]) {
        let span = 1 << (LEVELS - level);
        let (a0, a1, b0, b1) = (i * span, (i + 1) * span, j * span, (j + 1) * span);
        let c = [
            w.class(self, a0, b0),
            w.class(self, a1, b0),
            w.class(self, a0, b1),
            w.class(self, a1, b1),
        ];
        let t = cdf_table();
        let weight = (t[a1] - t[a0]) * (t[b1] - t[b0]);
        let uniform = c.iter().all(|&k| k == c[0]);
        if uniform && (!self.polygons.is_empty() || w.certified(a0, a1, b0, b1)) {
            out[c[0]] += weight;
            return;
        }
        if level == LEVELS {
            for k in c {
                out[k] += weight / 4.0;
            }
            return;
        }
        for (di, dj) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            self.cell(w, level + 1, 2 * i + di, 2 * j + dj, out);
        }
    }
}

impl ZoneSet {
    /// The zone masses by the midpoint rule on an `n × n` lattice of the whitened square
    /// [−6, 6]², turned by half a radian (boundaries straight in the angles would otherwise run
    /// along its rows, an error of order 1/n), each point given to the zone
    /// [`ZoneSet::classify`] says; the mass beyond the disk of radius 6 is below 2e-8. An
    /// independent check of every method, polygons included (the tests and the benchmark: at
    /// n = 900 within ≈ 3e-4 of n = 2400, which is within 1e-4 of the contours). Sums to 1.
    pub fn masses_lattice_of(
        &self,
        g: &AngleGaussian,
        frame: &TargetFrame,
        head_camera: &Point3<f64>,
        n: usize,
        out: &mut [f64],
    ) {
        let mut units = Vec::new();
        self.marker_directions(head_camera, &mut units);
        let d = &g.dist;
        let k = (1.0 - g.rho * g.rho).sqrt();
        let h = 12.0 / n.max(1) as f64;
        let pdf = |x: f64| (-0.5 * x * x).exp() / (2.0 * PI).sqrt();
        let (sa, ca) = 0.5f64.sin_cos();
        out.iter_mut().for_each(|v| *v = 0.0);
        for a in 0..n {
            let x = -6.0 + (a as f64 + 0.5) * h;
            for b in 0..n {
                let y = -6.0 + (b as f64 + 0.5) * h;
                let (u, v) = (ca * x - sa * y, sa * x + ca * y);
                let (st, ct) = (d.theta + d.sd_theta * u).sin_cos();
                let (sp, cp) = (d.phi + d.sd_phi * (g.rho * u + k * v)).sin_cos();
                let zone = self.classify(&to_camera(frame, -cp * st, sp, -cp * ct), &units);
                out[zone] += pdf(u) * pdf(v);
            }
        }
        let sum: f64 = out.iter().sum();
        out.iter_mut().for_each(|v| *v /= sum);
    }
}

/// Coarse cells per axis.
const COARSE: usize = 12;
/// Refinement levels of mixed cells (the fine grid of the normal weights).
const LEVELS: usize = 4;
/// Finest cells per axis.
const FINE: usize = COARSE << LEVELS;
/// Half-width of the quadrature square, in standard deviations.
const RADIUS: f64 = 4.5;

/// Standard normal coordinate of fine grid line `k`.
fn grid_u(k: usize) -> f64 {
    -RADIUS + 2.0 * RADIUS * k as f64 / FINE as f64
}

/// Φ at the fine grid lines, with the ends at 0 and 1 (the outer cells reach to infinity).
fn cdf_table() -> &'static [f64] {
    static TABLE: OnceLock<Vec<f64>> = OnceLock::new();
    TABLE.get_or_init(|| {
        // Φ by composite Simpson integration of the density from −12 (Φ(−12) ≈ 2e-33), 64
        // sub-steps per grid line: accurate to ~1e-14.
        let density = |x: f64| (-0.5 * x * x).exp() / (2.0 * PI).sqrt();
        let simpson = |a: f64, b: f64, n: usize| {
            let h = (b - a) / n as f64;
            let mut s = density(a) + density(b);
            for k in 1..n {
                s += density(a + k as f64 * h) * if k % 2 == 1 { 4.0 } else { 2.0 };
            }
            s * h / 3.0
        };
        let mut t = vec![0.0; FINE + 1];
        let mut acc = simpson(-12.0, grid_u(0), 4096);
        for (k, v) in t.iter_mut().enumerate().skip(1) {
            acc += simpson(grid_u(k - 1), grid_u(k), 64);
            *v = acc;
        }
        t[0] = 0.0;
        t[FINE] = 1.0;
        t
    })
}

/// Reusable buffers of the grid quadrature (classification cache of the grid points).
#[derive(Debug, Clone)]
pub(super) struct GridWorkspace {
    generation: u32,
    stamp: Vec<u32>,
    class: Vec<u16>,
    deciding: Vec<Classified>,
    dirs: Vec<Vector3<f64>>,
    theta_stamp: Vec<u32>,
    theta_sc: Vec<(f64, f64)>,
    phi_stamp: Vec<u32>,
    phi_sc: Vec<(f64, f64)>,
    units: Vec<Vector3<f64>>,
    near_units: Vec<Vector3<f64>>,
    near_zones: Vec<usize>,
    dist: GazeDistribution,
    /// Correlation of θ and φ: `φ = μφ + σφ(ρu + √(1 − ρ²)v)` for the grid's `(u, v)`.
    rho: f64,
    frame: TargetFrame,
}

impl Default for GridWorkspace {
    fn default() -> Self {
        let n = FINE + 1;
        Self {
            generation: 0,
            stamp: vec![0; n * n],
            class: vec![0; n * n],
            deciding: vec![
                Classified {
                    zone: 0,
                    margin: 0.0,
                };
                n * n
            ],
            dirs: vec![Vector3::zeros(); n * n],
            theta_stamp: vec![0; n],
            theta_sc: vec![(0.0, 1.0); n],
            phi_stamp: vec![0; n],
            phi_sc: vec![(0.0, 1.0); n],
            units: Vec::new(),
            near_units: Vec::new(),
            near_zones: Vec::new(),
            dist: GazeDistribution {
                theta: 0.0,
                phi: 0.0,
                sd_theta: 1.0,
                sd_phi: 1.0,
            },
            rho: 0.0,
            frame: TargetFrame::Camera,
        }
    }
}

impl GridWorkspace {
    fn begin(
        &mut self,
        zones: &ZoneSet,
        g: &AngleGaussian,
        frame: &TargetFrame,
        head: &Point3<f64>,
    ) {
        let d = &g.dist;
        let (rho, rho_c) = (g.rho, (1.0 - g.rho * g.rho).sqrt());
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            self.stamp.iter_mut().for_each(|s| *s = 0);
            self.theta_stamp.iter_mut().for_each(|s| *s = 0);
            self.phi_stamp.iter_mut().for_each(|s| *s = 0);
            self.generation = 1;
        }
        self.dist = *d;
        self.rho = g.rho;
        self.frame = *frame;
        let mut units = std::mem::take(&mut self.units);
        zones.marker_directions(head, &mut units);
        // The quadrature square lies within ρ of the mean direction d0 (ρ from its mapped
        // corners and edge midpoints, with a margin).
        let dir = |u: f64, v: f64| {
            let (st, ct) = (d.theta + d.sd_theta * u).sin_cos();
            let (sp, cp) = (d.phi + d.sd_phi * (rho * u + rho_c * v)).sin_cos();
            to_camera(frame, -cp * st, sp, -cp * ct)
        };
        let d0 = dir(0.0, 0.0);
        let mut rho = 0.0f64;
        for (u, v) in [
            (1.0, 1.0),
            (1.0, -1.0),
            (-1.0, 1.0),
            (-1.0, -1.0),
            (1.0, 0.0),
            (-1.0, 0.0),
            (0.0, 1.0),
            (0.0, -1.0),
        ] {
            rho = rho.max(d0.angle(&dir(RADIUS * u, RADIUS * v)));
        }
        let rho = 1.25 * rho + 1e-3;
        zones.near_markers(&d0, rho, &units, &mut self.near_units, &mut self.near_zones);
        self.units = units;
    }

    fn class(&mut self, zones: &ZoneSet, a: usize, b: usize) -> usize {
        let idx = a * (FINE + 1) + b;
        if self.stamp[idx] == self.generation {
            return self.class[idx] as usize;
        }
        if self.theta_stamp[a] != self.generation {
            self.theta_sc[a] = (self.dist.theta + self.dist.sd_theta * grid_u(a)).sin_cos();
            self.theta_stamp[a] = self.generation;
        }
        let (sp, cp) = if self.rho == 0.0 {
            if self.phi_stamp[b] != self.generation {
                self.phi_sc[b] = (self.dist.phi + self.dist.sd_phi * grid_u(b)).sin_cos();
                self.phi_stamp[b] = self.generation;
            }
            self.phi_sc[b]
        } else {
            let v = self.rho * grid_u(a) + (1.0 - self.rho * self.rho).sqrt() * grid_u(b);
            (self.dist.phi + self.dist.sd_phi * v).sin_cos()
        };
        let (st, ct) = self.theta_sc[a];
        let d = to_camera(&self.frame, -cp * st, sp, -cp * ct);
        let c = if zones.polygons.is_empty() {
            zones.classify_with_margin(&d, &self.near_units, &self.near_zones)
        } else {
            // Polygon zones: no margin is computed; uniform corners are taken as uniform.
            Classified {
                zone: zones.classify_among(&d, &self.near_units, &self.near_zones),
                margin: f64::INFINITY,
            }
        };
        self.stamp[idx] = self.generation;
        self.class[idx] = c.zone as u16;
        self.deciding[idx] = c;
        self.dirs[idx] = d;
        c.zone
    }

    /// Whether a cell whose corners share a zone certainly has that zone throughout: every
    /// point of the cell is within half its longer diagonal (chord, with 10% for the cell's
    /// curvature) of a corner, and each corner's margin is larger than that.
    fn certified(&self, a0: usize, a1: usize, b0: usize, b1: usize) -> bool {
        let at = |a: usize, b: usize| a * (FINE + 1) + b;
        let (p00, p10, p01, p11) = (at(a0, b0), at(a1, b0), at(a0, b1), at(a1, b1));
        let diagonal = (self.dirs[p00] - self.dirs[p11])
            .norm()
            .max((self.dirs[p10] - self.dirs[p01]).norm());
        let needed = 0.55 * diagonal;
        [p00, p10, p01, p11]
            .iter()
            .all(|&p| self.deciding[p].margin > needed)
    }
}
