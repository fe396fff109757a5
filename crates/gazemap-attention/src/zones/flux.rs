//! The integrand of the contour masses (module `contour`) at a batch of boundary points, in
//! struct-of-arrays form so that its loops vectorize (SIMD chosen at run time,
//! [`gazemap_gp::vectorized`]).
//!
//! A point is a model-space direction `d` (not unit) on a curve of a cell's boundary, with the
//! curve's derivative `d'` there and the branch of θ of the cell being integrated. Its angles
//! are `θ = atan2(−d_x, −d_z)` (in the branch: within π of the branch's centre) and
//! `φ = atan2(d_y, |d_xz|)`, their slopes `θ' = (d_z d'_x − d_x d'_z)/|d_xz|²` and
//! `φ' = (|d_xz|² d'_y − d_y (d_xz·d'_xz))/(|d_xz| |d|²)`. In each Gaussian's whitened plane
//! (`z1 = (θ − μθ)/σθ`, `z2 = k((φ − μφ)/σφ − ρ z1)`, `k = 1/√(1 − ρ²)`) the point keeps `z`,
//! `|z|`, the tail `e^{−|z|²/2}`, and the integrand summed over the Gaussians:
//! `g(|z|²) (z × z')`, `g(t) = (1 − e^{−t/2})/t` (its series below t = 1e-2,
//! truncated at t⁴: remainder below 3e-15).

use gazemap_gp::{exp_neg, vectorized};

use super::column::atan2_fast;
use std::f64::consts::{PI, TAU};

/// Most Gaussians integrated at once: the prediction and its reflections across both poles.
pub(super) const PLANES: usize = 3;

/// One Gaussian of the model-angle plane, whitened: `z1 = (θ − μθ)/σθ`,
/// `z2 = k((φ − μφ)/σφ − ρ z1)`, `k = 1/√(1 − ρ²)`. Its μθ is the branch's (per point).
#[derive(Debug, Clone, Copy)]
pub(super) struct Plane {
    pub(super) mu: (f64, f64),
    pub(super) inv_sd: (f64, f64),
    pub(super) rho: f64,
    pub(super) k: f64,
}

/// The Gaussians integrated over the cells: the prediction, and its reflections across the
/// model poles where they carry mass (the first `n` of `planes`).
#[derive(Debug, Clone, Copy)]
pub(super) struct Planes {
    pub(super) planes: [Plane; PLANES],
    pub(super) n: usize,
}

/// A point to evaluate: model direction, its derivative, the branch's centre and each
/// Gaussian's μθ in the branch.
#[derive(Debug, Clone, Copy)]
struct Input {
    d: [f64; 3],
    dd: [f64; 3],
    centre: f64,
    means: [f64; PLANES],
}

/// One Gaussian's values at the points: whitened coordinates, radius and tail.
#[derive(Debug, Clone, Default)]
pub(super) struct PlaneValues {
    /// μθ of the point's branch (the input's, in columns).
    mu_theta: Vec<f64>,
    pub(super) z1: Vec<f64>,
    pub(super) z2: Vec<f64>,
    /// `|z|`.
    pub(super) r: Vec<f64>,
    /// `e^{−|z|²/2}`.
    pub(super) tail: Vec<f64>,
}

/// Boundary points: the inputs pushed one at a time ([`Points::push`]); at
/// [`Points::evaluate`] those pushed since the last call are laid out in columns (struct of
/// arrays) and their outputs filled.
#[derive(Debug, Clone, Default)]
pub(super) struct Points {
    inputs: Vec<Input>,
    d: [Vec<f64>; 3],
    dd: [Vec<f64>; 3],
    centre: Vec<f64>,
    /// θ in the branch (output).
    pub(super) theta: Vec<f64>,
    /// φ (output).
    pub(super) phi: Vec<f64>,
    theta_slope: Vec<f64>,
    phi_slope: Vec<f64>,
    pub(super) planes: [PlaneValues; PLANES],
    /// The integrand, summed over the Gaussians (output).
    pub(super) flux: Vec<f64>,
    done: usize,
}

impl Points {
    pub(super) fn clear(&mut self) {
        self.inputs.clear();
        self.done = 0;
    }

    /// Points pushed so far.
    pub(super) fn len(&self) -> usize {
        self.inputs.len()
    }

    /// Adds the point of model direction `d` with derivative `dd` along its curve, in the
    /// branch of θ `(centre − π, centre + π]` where the Gaussians' μθ are `means`; returns its
    /// index.
    pub(super) fn push(
        &mut self,
        d: [f64; 3],
        dd: [f64; 3],
        (centre, means): (f64, [f64; PLANES]),
    ) -> usize {
        self.inputs.push(Input {
            d,
            dd,
            centre,
            means,
        });
        self.inputs.len() - 1
    }

    /// Fills the outputs of the points pushed since the last call.
    pub(super) fn evaluate(&mut self, g: &Planes) {
        let (from, to) = (self.done, self.len());
        if from == to {
            return;
        }
        let [x, y, z] = &mut self.d;
        let [dx, dy, dz] = &mut self.dd;
        for v in [
            x,
            y,
            z,
            dx,
            dy,
            dz,
            &mut self.centre,
            &mut self.theta,
            &mut self.phi,
            &mut self.theta_slope,
            &mut self.phi_slope,
            &mut self.flux,
        ] {
            grow(v, to);
        }
        for p in &mut self.planes[..g.n] {
            for v in [&mut p.mu_theta, &mut p.z1, &mut p.z2, &mut p.r, &mut p.tail] {
                grow(v, to);
            }
        }
        // The new inputs into columns (slices of one length: no bounds checks).
        let inputs = &self.inputs[from..to];
        for k in 0..3 {
            let (d, dd) = (&mut self.d[k][from..to], &mut self.dd[k][from..to]);
            for ((d, dd), input) in d.iter_mut().zip(dd.iter_mut()).zip(inputs) {
                *d = input.d[k];
                *dd = input.dd[k];
            }
        }
        for (c, input) in self.centre[from..to].iter_mut().zip(inputs) {
            *c = input.centre;
        }
        for (p, values) in self.planes[..g.n].iter_mut().enumerate() {
            for (m, input) in values.mu_theta[from..to].iter_mut().zip(inputs) {
                *m = input.means[p];
            }
        }
        let this = &mut *self;
        vectorized(
            #[inline(always)]
            || this.kernel(g, from, to),
        );
        self.done = to;
    }

    /// The angles, slopes and integrand of points `from..to` (loops over points: they
    /// vectorize).
    #[inline(always)]
    fn kernel(&mut self, g: &Planes, from: usize, to: usize) {
        let [x, y, z] = &self.d;
        let [dx, dy, dz] = &self.dd;
        let (x, y, z) = (&x[from..to], &y[from..to], &z[from..to]);
        let (dx, dy, dz) = (&dx[from..to], &dy[from..to], &dz[from..to]);
        let centre = &self.centre[from..to];
        let theta = &mut self.theta[from..to];
        let phi = &mut self.phi[from..to];
        let ts = &mut self.theta_slope[from..to];
        let ps = &mut self.phi_slope[from..to];
        for i in 0..theta.len() {
            let (x, y, z) = (x[i], y[i], z[i]);
            let xz2 = x * x + z * z;
            let xz = xz2.sqrt();
            let t = atan2_fast(-x, -z);
            let off = t - centre[i];
            let t = if off > PI {
                t - TAU
            } else if off <= -PI {
                t + TAU
            } else {
                t
            };
            theta[i] = t;
            phi[i] = atan2_fast(y, xz);
            // One division for both slopes' denominators.
            let r2 = xz2 + y * y;
            let inv = 1.0 / (xz2 * xz * r2);
            ts[i] = (z * dx[i] - x * dz[i]) * (inv * xz * r2);
            ps[i] = (xz2 * dy[i] - y * (x * dx[i] + z * dz[i])) * (inv * xz2);
        }
        let flux = &mut self.flux[from..to];
        flux.fill(0.0);
        for (values, p) in self.planes.iter_mut().zip(&g.planes[..g.n]) {
            let mu = &values.mu_theta[from..to];
            let z1 = &mut values.z1[from..to];
            let z2 = &mut values.z2[from..to];
            let r = &mut values.r[from..to];
            let tail = &mut values.tail[from..to];
            let (ia, ib, rho, k, mu_phi) = (p.inv_sd.0, p.inv_sd.1, p.rho, p.k, p.mu.1);
            for i in 0..flux.len() {
                let a = (theta[i] - mu[i]) * ia;
                let b = k * ((phi[i] - mu_phi) * ib - rho * a);
                let da = ts[i] * ia;
                let db = k * (ps[i] * ib - rho * da);
                let t = a * a + b * b;
                let e = exp_neg(0.5 * t);
                flux[i] += g_of(t, e) * (a * db - b * da);
                z1[i] = a;
                z2[i] = b;
                r[i] = t.sqrt();
                tail[i] = e;
            }
        }
    }

    /// Point `i`'s whitened coordinates in Gaussian `p`.
    pub(super) fn z(&self, p: usize, i: usize) -> [f64; 2] {
        [self.planes[p].z1[i], self.planes[p].z2[i]]
    }
}

/// `g(t) = (1 − e^{−t/2})/t` given `e = e^{−t/2}`: its series below t = 1e-2 (truncated at t⁴,
/// remainder below 3e-15), branch-free (a select), for the kernel and the pole closure.
#[inline(always)]
pub(super) fn g_of(t: f64, e: f64) -> f64 {
    let series = 0.5 - t * (1.0 / 8.0 - t * (1.0 / 48.0 - t * (1.0 / 384.0 - t * (1.0 / 3840.0))));
    if t < 1e-2 { series } else { (1.0 - e) / t }
}

/// Makes `v` at least `len` long (never shorter: the columns are reused across frames).
fn grow(v: &mut Vec<f64>, len: usize) {
    if v.len() < len {
        v.resize(len, 0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The kernel against the integrand written out with std's functions, on points of every
    /// octant, near the mean, far in the tail and across the branch's seam.
    #[test]
    fn the_kernel_matches_the_integrand_by_std() {
        let plane = |mu, rho: f64| Plane {
            mu,
            inv_sd: (1.0 / 0.14, 1.0 / 0.22),
            rho,
            k: 1.0 / (1.0 - rho * rho).sqrt(),
        };
        let g = Planes {
            planes: [
                plane((0.3, -0.2), 0.4),
                plane((0.3 + PI, -PI + 0.2), -0.4),
                plane((0.0, 0.0), 0.0),
            ],
            n: 2,
        };
        let mut pts = Points::default();
        let mut cases = Vec::new();
        for i in 0..200 {
            let a = i as f64 * 0.731;
            let d = [a.sin() * 1.3, (1.7 * a).cos() * 0.8, a.cos() * 0.9 - 0.2];
            let dd = [(0.3 * a).cos(), a.sin() * 0.5, -(2.1 * a).sin()];
            let centre = 0.3 + (i % 5) as f64 * 1.4 - 2.8;
            let near = |m: f64| m - TAU * ((m - centre) / TAU).round();
            let means = [near(0.3), near(0.3 + PI), 0.0];
            pts.push(d, dd, (centre, means));
            cases.push((d, dd, centre, means));
        }
        // Points near the prediction's mean (θ, φ) = (0.3, −0.2): the series of g.
        for k in 0..6 {
            let (t, f) = (0.3 + 1e-3 * k as f64, -0.2 - 3e-4 * k as f64);
            let d = [-f.cos() * t.sin(), f.sin(), -f.cos() * t.cos()];
            let dd = [0.2, -0.7, 0.1 * k as f64];
            let means = [0.3, 0.3 + PI, 0.0];
            pts.push(d, dd, (0.3, means));
            cases.push((d, dd, 0.3, means));
        }
        pts.evaluate(&g);
        for (i, (d, dd, centre, means)) in cases.into_iter().enumerate() {
            let mut theta = (-d[0]).atan2(-d[2]);
            while theta - centre > PI {
                theta -= TAU;
            }
            while theta - centre <= -PI {
                theta += TAU;
            }
            let xz = d[0].hypot(d[2]);
            let phi = d[1].atan2(xz);
            let ts = (d[2] * dd[0] - d[0] * dd[2]) / (xz * xz);
            let r2 = xz * xz + d[1] * d[1];
            let ps = (xz * xz * dd[1] - d[1] * (d[0] * dd[0] + d[2] * dd[2])) / (xz * r2);
            let mut flux = 0.0;
            for (p, (q, mean)) in g.planes[..g.n].iter().zip(means).enumerate() {
                let a = (theta - mean) * q.inv_sd.0;
                let b = q.k * ((phi - q.mu.1) * q.inv_sd.1 - q.rho * a);
                let da = ts * q.inv_sd.0;
                let db = q.k * (ps * q.inv_sd.1 - q.rho * da);
                let t = a * a + b * b;
                let g = if t == 0.0 {
                    0.5
                } else {
                    -(-0.5 * t).exp_m1() / t
                };
                flux += g * (a * db - b * da);
                let [za, zb] = pts.z(p, i);
                assert!((za - a).abs() < 1e-7 && (zb - b).abs() < 1e-7, "z at {i}");
                // The tail against std's exp at the kernel's own z (its exp is within a few
                // ulp; z itself differs by atan2_fast's 1e-9 rad over σ).
                let tail = (-0.5 * (za * za + zb * zb)).exp();
                assert!(
                    (pts.planes[p].tail[i] - tail).abs() <= 1e-14 * tail + 1e-300,
                    "tail at {i}: {} vs {tail}",
                    pts.planes[p].tail[i]
                );
            }
            assert!((pts.theta[i] - theta).abs() < 1e-9, "θ at {i}");
            assert!(
                (pts.flux[i] - flux).abs() < 1e-8 * (1.0 + flux.abs()),
                "flux at {i}: {} vs {flux}",
                pts.flux[i]
            );
        }
    }
}
