//! The global refinement (bundle adjustment): Levenberg–Marquardt on the corner reprojection
//! errors of every detection through its view's camera model with distortion, with a Huber
//! loss (iteratively reweighted), the normal equations reduced by a Schur complement on the view
//! poses, and the marginal covariance of every free tag pose from the reduced system.
//!
//! Parameters. A view's pose is `camera_from_world` (`p_cam = R_c p_world + t_c`), a tag's is
//! `world_from_tag` (`p_world = R_t p_tag + t_t`); one of them is fixed (the gauge: the
//! reference view, or the central tag). A step perturbs each rotation on the left,
//! `R ← exp([ω]×) R`, and each translation additively, `t ← t + δt`, so a tag's translation
//! parameters are its centre in the world frame and their covariance block is the centre's.
//!
//! Jacobians of the camera point `X = R_c (R_t p + t_t) + t_c` of tag corner `p`:
//! `∂X/∂ω_c = −[R_c X_w]×`, `∂X/∂t_c = I`, `∂X/∂ω_t = −R_c [R_t p]×`, `∂X/∂t_t = R_c`,
//! chained with the camera's `∂(u, v)/∂X` ([`PinholeCamera::project_with_jacobian`]); they are
//! checked against central differences in the tests.

use std::collections::BTreeMap;

use gazemap_geometry::PinholeCamera;
use nalgebra::{
    DMatrix, DVector, Isometry3, Matrix2x3, Matrix3, Matrix6, Point2, Point3, SMatrix,
    Translation3, UnitQuaternion, Vector3, Vector6,
};

/// Tag corners in half tag sizes, in AprilTag's order `p0…p3` (`docs/conventions.md`).
pub(crate) const TAG_CORNERS: [[f64; 2]; 4] = [[-1.0, 1.0], [1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]];

/// The corners of a tag of edge `size_m` in its own frame.
pub(crate) fn tag_corners(size_m: f64) -> [Point3<f64>; 4] {
    let h = 0.5 * size_m;
    TAG_CORNERS.map(|[x, y]| Point3::new(h * x, h * y, 0.0))
}

/// One detection in the refinement.
#[derive(Debug, Clone)]
pub(crate) struct Obs {
    pub view: usize,
    pub tag: u32,
    pub corners: [Point2<f64>; 4],
}

/// The unknowns.
#[derive(Debug, Clone)]
pub(crate) struct State {
    /// `camera_from_world` of each view (`None`: the view takes no part).
    pub views: Vec<Option<Isometry3<f64>>>,
    /// `world_from_tag` of each tag.
    pub tags: BTreeMap<u32, Isometry3<f64>>,
}

/// What is held fixed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Gauge {
    View(usize),
    Tag(u32),
}

/// Settings of one refinement.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LmSettings {
    pub huber_px: f64,
    pub max_iterations: usize,
    pub tolerance: f64,
}

/// The problem: cameras, tag sizes, observations.
pub(crate) struct Bundle<'a> {
    pub cameras: &'a [PinholeCamera],
    pub sizes: &'a BTreeMap<u32, f64>,
    pub obs: &'a [Obs],
    pub gauge: Gauge,
}

/// The result of [`Bundle::refine`].
#[derive(Debug, Clone)]
pub(crate) struct LmReport {
    pub iterations: usize,
    /// False when the iteration limit stopped it.
    pub converged: bool,
}

/// Per-corner residual vectors (pixels) of an observation, or `None` when a corner is not
/// projectable.
pub(crate) fn residuals(
    camera: &PinholeCamera,
    camera_from_world: &Isometry3<f64>,
    world_from_tag: &Isometry3<f64>,
    size_m: f64,
    observed: &[Point2<f64>; 4],
) -> Option<[nalgebra::Vector2<f64>; 4]> {
    let corners = tag_corners(size_m);
    let mut out = [nalgebra::Vector2::zeros(); 4];
    for k in 0..4 {
        let x = camera_from_world * (world_from_tag * corners[k]);
        out[k] = camera.project(&x)? - observed[k];
    }
    Some(out)
}

/// Residual and its 2×12 Jacobian (view ω, view t, tag ω, tag t) for one corner.
pub(crate) fn corner_jacobian(
    camera: &PinholeCamera,
    camera_from_world: &Isometry3<f64>,
    world_from_tag: &Isometry3<f64>,
    corner_in_tag: &Point3<f64>,
    observed: &Point2<f64>,
) -> Option<(nalgebra::Vector2<f64>, SMatrix<f64, 2, 12>)> {
    let r_t = world_from_tag.rotation.to_rotation_matrix();
    let r_c = camera_from_world.rotation.to_rotation_matrix();
    let rotated_tag = r_t * corner_in_tag.coords;
    let x_w = rotated_tag + world_from_tag.translation.vector;
    let rotated_w = r_c * x_w;
    let x_c = Point3::from(rotated_w + camera_from_world.translation.vector);
    let (pixel, j_proj): (Point2<f64>, Matrix2x3<f64>) = camera.project_with_jacobian(&x_c)?;
    let mut j = SMatrix::<f64, 2, 12>::zeros();
    let d_wc = -skew(&rotated_w);
    let d_wt = -(r_c.matrix() * skew(&rotated_tag));
    j.fixed_view_mut::<2, 3>(0, 0).copy_from(&(j_proj * d_wc));
    j.fixed_view_mut::<2, 3>(0, 3).copy_from(&j_proj);
    j.fixed_view_mut::<2, 3>(0, 6).copy_from(&(j_proj * d_wt));
    j.fixed_view_mut::<2, 3>(0, 9)
        .copy_from(&(j_proj * r_c.matrix()));
    Some((pixel - observed, j))
}

pub(crate) fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Applies a step `(ω, δt)` on the left.
pub(crate) fn perturb(pose: &Isometry3<f64>, step: &Vector6<f64>) -> Isometry3<f64> {
    let omega = Vector3::new(step[0], step[1], step[2]);
    let dt = Vector3::new(step[3], step[4], step[5]);
    let rotation = UnitQuaternion::from_scaled_axis(omega) * pose.rotation;
    Isometry3::from_parts(
        Translation3::from(pose.translation.vector + dt),
        rotation.renormalize_fast_owned(),
    )
}

trait Renorm {
    fn renormalize_fast_owned(self) -> Self;
}
impl Renorm for UnitQuaternion<f64> {
    fn renormalize_fast_owned(mut self) -> Self {
        self.renormalize_fast();
        self
    }
}

/// Huber weight of a corner residual of norm `e`.
fn huber_weight(e: f64, k: f64) -> f64 {
    if e <= k { 1.0 } else { k / e }
}

/// Huber cost of a corner residual of norm `e` (`e²` inside, `2ke − k²` outside).
fn huber_cost(e: f64, k: f64) -> f64 {
    if e <= k { e * e } else { 2.0 * k * e - k * k }
}

/// The reduced matrix `S`, its right-hand side, and `A⁻¹` per free view.
type Reduced = (DMatrix<f64>, DVector<f64>, Vec<Matrix6<f64>>);

/// The normal equations in blocks.
struct Normal {
    /// Free views and their parameter blocks.
    view_index: BTreeMap<usize, usize>,
    /// Free tags and their parameter blocks.
    tag_index: BTreeMap<u32, usize>,
    a: Vec<Matrix6<f64>>,
    gv: Vec<Vector6<f64>>,
    c: Vec<Matrix6<f64>>,
    gt: Vec<Vector6<f64>>,
    /// `B` blocks by (view block, tag block).
    b: BTreeMap<(usize, usize), Matrix6<f64>>,
    /// Σ w e² and the number of scalar residuals.
    weighted_sq: f64,
    residual_count: usize,
}

impl Bundle<'_> {
    fn size(&self, tag: u32) -> f64 {
        self.sizes[&tag]
    }

    fn view_is_free(&self, v: usize) -> bool {
        self.gauge != Gauge::View(v)
    }

    fn tag_is_free(&self, t: u32) -> bool {
        self.gauge != Gauge::Tag(t)
    }

    /// The robust cost, or infinity when a corner is not projectable.
    pub fn cost(&self, state: &State, huber: f64) -> f64 {
        let mut total = 0.0;
        for o in self.obs {
            let Some(view) = state.views[o.view].as_ref() else {
                continue;
            };
            let tag = &state.tags[&o.tag];
            match residuals(
                &self.cameras[o.view],
                view,
                tag,
                self.size(o.tag),
                &o.corners,
            ) {
                Some(r) => total += r.iter().map(|e| huber_cost(e.norm(), huber)).sum::<f64>(),
                None => return f64::INFINITY,
            }
        }
        total
    }

    /// RMS corner residual norm (pixels) of each observation.
    pub fn observation_rms(&self, state: &State) -> Vec<f64> {
        self.obs
            .iter()
            .map(|o| {
                let Some(view) = state.views[o.view].as_ref() else {
                    return f64::NAN;
                };
                let tag = &state.tags[&o.tag];
                residuals(
                    &self.cameras[o.view],
                    view,
                    tag,
                    self.size(o.tag),
                    &o.corners,
                )
                .map_or(f64::INFINITY, |r| {
                    (r.iter().map(|e| e.norm_squared()).sum::<f64>() / 4.0).sqrt()
                })
            })
            .collect()
    }

    fn normal(&self, state: &State, huber: f64) -> Normal {
        let mut view_index = BTreeMap::new();
        let mut tag_index = BTreeMap::new();
        for o in self.obs {
            if state.views[o.view].is_none() {
                continue;
            }
            if self.view_is_free(o.view) {
                let n = view_index.len();
                view_index.entry(o.view).or_insert(n);
            }
            if self.tag_is_free(o.tag) {
                let n = tag_index.len();
                tag_index.entry(o.tag).or_insert(n);
            }
        }
        let (nv, nt) = (view_index.len(), tag_index.len());
        let mut n = Normal {
            view_index,
            tag_index,
            a: vec![Matrix6::zeros(); nv],
            gv: vec![Vector6::zeros(); nv],
            c: vec![Matrix6::zeros(); nt],
            gt: vec![Vector6::zeros(); nt],
            b: BTreeMap::new(),
            weighted_sq: 0.0,
            residual_count: 0,
        };
        for o in self.obs {
            let Some(view) = state.views[o.view].as_ref() else {
                continue;
            };
            let tag = &state.tags[&o.tag];
            let corners = tag_corners(self.size(o.tag));
            let vi = n.view_index.get(&o.view).copied();
            let ti = n.tag_index.get(&o.tag).copied();
            let mut block_b = Matrix6::zeros();
            for (corner, observed) in corners.iter().zip(&o.corners) {
                let Some((r, j)) =
                    corner_jacobian(&self.cameras[o.view], view, tag, corner, observed)
                else {
                    continue;
                };
                let w = huber_weight(r.norm(), huber);
                n.weighted_sq += w * r.norm_squared();
                n.residual_count += 2;
                let jv = j.fixed_view::<2, 6>(0, 0).into_owned();
                let jt = j.fixed_view::<2, 6>(0, 6).into_owned();
                if let Some(vi) = vi {
                    n.a[vi] += w * jv.transpose() * jv;
                    n.gv[vi] -= w * jv.transpose() * r;
                }
                if let Some(ti) = ti {
                    n.c[ti] += w * jt.transpose() * jt;
                    n.gt[ti] -= w * jt.transpose() * r;
                }
                if vi.is_some() && ti.is_some() {
                    block_b += w * jv.transpose() * jt;
                }
            }
            if let (Some(vi), Some(ti)) = (vi, ti) {
                *n.b.entry((vi, ti)).or_insert_with(Matrix6::zeros) += block_b;
            }
        }
        n
    }

    /// The Schur complement on the views, `S = C − Bᵀ A⁻¹ B` (tags × tags), and its right-hand
    /// side, with Marquardt damping `λ` on the diagonals. Also returns `A⁻¹` per view.
    fn reduced(n: &Normal, lambda: f64) -> Option<Reduced> {
        let nt = n.c.len();
        let damp = |m: &Matrix6<f64>| {
            let mut d = *m;
            for i in 0..6 {
                d[(i, i)] += lambda * m[(i, i)].max(1e-9) + 1e-12;
            }
            d
        };
        let a_inv: Vec<Matrix6<f64>> =
            n.a.iter()
                .map(|a| damp(a).cholesky().map(|c| c.inverse()))
                .collect::<Option<_>>()?;
        let mut s = DMatrix::zeros(6 * nt, 6 * nt);
        let mut rhs = DVector::zeros(6 * nt);
        for (ti, c) in n.c.iter().enumerate() {
            s.fixed_view_mut::<6, 6>(6 * ti, 6 * ti).copy_from(&damp(c));
            rhs.fixed_rows_mut::<6>(6 * ti).copy_from(&n.gt[ti]);
        }
        // Group B blocks by view.
        let mut by_view: Vec<Vec<(usize, Matrix6<f64>)>> = vec![Vec::new(); n.a.len()];
        for (&(vi, ti), b) in &n.b {
            by_view[vi].push((ti, *b));
        }
        for (vi, blocks) in by_view.iter().enumerate() {
            let ai = &a_inv[vi];
            for (ti, bi) in blocks {
                let left = bi.transpose() * ai;
                rhs.fixed_rows_mut::<6>(6 * ti)
                    .sub_assign(&(left * n.gv[vi]));
                for (tj, bj) in blocks {
                    let mut block = s.fixed_view_mut::<6, 6>(6 * ti, 6 * tj);
                    block -= left * bj;
                }
            }
        }
        Some((s, rhs, a_inv))
    }

    /// Levenberg–Marquardt from `state`, in place.
    pub fn refine(&self, state: &mut State, settings: &LmSettings) -> LmReport {
        let k = settings.huber_px;
        let mut cost = self.cost(state, k);
        let mut lambda = 1e-4;
        let mut iterations = 0;
        let mut converged = false;
        while iterations < settings.max_iterations {
            iterations += 1;
            let n = self.normal(state, k);
            let mut accepted = false;
            for _ in 0..12 {
                let Some((s, rhs, a_inv)) = Self::reduced(&n, lambda) else {
                    lambda *= 10.0;
                    continue;
                };
                let Some(chol) = s.cholesky() else {
                    lambda *= 10.0;
                    continue;
                };
                let dt = chol.solve(&rhs);
                let mut candidate = state.clone();
                for (&tag, &ti) in &n.tag_index {
                    let step = Vector6::from_iterator(dt.rows(6 * ti, 6).iter().copied());
                    let pose = candidate.tags.get_mut(&tag).expect("free tag");
                    *pose = perturb(pose, &step);
                }
                let mut by_view: Vec<Vector6<f64>> = n.gv.clone();
                for (&(vi, ti), b) in &n.b {
                    let step = Vector6::from_iterator(dt.rows(6 * ti, 6).iter().copied());
                    by_view[vi] -= b * step;
                }
                for (&view, &vi) in &n.view_index {
                    let step = a_inv[vi] * by_view[vi];
                    let pose = candidate.views[view].as_mut().expect("used view");
                    *pose = perturb(pose, &step);
                }
                let new_cost = self.cost(&candidate, k);
                if new_cost < cost {
                    let decrease = (cost - new_cost) / cost.max(f64::MIN_POSITIVE);
                    *state = candidate;
                    cost = new_cost;
                    lambda = (lambda / 10.0).max(1e-12);
                    accepted = true;
                    if decrease < settings.tolerance {
                        converged = true;
                    }
                    break;
                }
                lambda *= 10.0;
            }
            if !accepted {
                // No step decreases the cost any more: a minimum to working precision.
                converged = true;
            }
            if converged {
                break;
            }
        }
        LmReport {
            iterations,
            converged,
        }
    }

    /// The covariance (m²) of every free tag's centre, `σ̂² [S⁻¹]_tt`, with `σ̂²` the weighted
    /// residual variance per scalar residual (`Σ w e² / (m − n)`); also returns `σ̂` (px).
    pub fn centre_covariances(&self, state: &State) -> Option<(BTreeMap<u32, Matrix3<f64>>, f64)> {
        let n = self.normal(state, f64::INFINITY);
        let (s, _, _) = Self::reduced(&n, 0.0)?;
        let params = 6 * (n.a.len() + n.c.len());
        let dof = n.residual_count.saturating_sub(params).max(1);
        let sigma2 = n.weighted_sq / dof as f64;
        let s_inv = s.cholesky()?.inverse();
        let mut out = BTreeMap::new();
        for (&tag, &ti) in &n.tag_index {
            let block: Matrix3<f64> = s_inv
                .fixed_view::<3, 3>(6 * ti + 3, 6 * ti + 3)
                .into_owned();
            out.insert(tag, sigma2 * block);
        }
        Some((out, sigma2.sqrt()))
    }
}

use std::ops::SubAssign;

#[cfg(test)]
mod tests {
    use super::*;
    use gazemap_geometry::{Distortion, ImageSize, Intrinsics};

    fn camera() -> PinholeCamera {
        PinholeCamera::new(
            ImageSize {
                width: 1280,
                height: 960,
            },
            Intrinsics {
                fx: 1000.0,
                fy: 1010.0,
                cx: 641.0,
                cy: 479.0,
            },
            Distortion {
                k1: -0.2,
                k2: 0.05,
                k3: 0.0,
                p1: 0.001,
                p2: -0.0005,
            },
        )
        .unwrap()
    }

    #[test]
    fn corner_jacobian_matches_central_differences() {
        let cam = camera();
        let view = Isometry3::from_parts(
            Translation3::new(0.05, -0.02, 0.6),
            UnitQuaternion::from_euler_angles(0.2, -0.3, 0.1),
        );
        let tag = Isometry3::from_parts(
            Translation3::new(0.1, 0.05, 0.2),
            UnitQuaternion::from_euler_angles(-0.4, 0.5, 0.7),
        );
        let corner = Point3::new(0.025, -0.025, 0.0);
        let observed = Point2::new(600.0, 500.0);
        let (_, j) = corner_jacobian(&cam, &view, &tag, &corner, &observed).unwrap();
        let h = 1e-6;
        for i in 0..12 {
            let mut step = Vector6::zeros();
            step[i % 6] = h;
            let eval = |s: f64| {
                let (v, t) = if i < 6 {
                    (perturb(&view, &(step * s)), tag)
                } else {
                    (view, perturb(&tag, &(step * s)))
                };
                corner_jacobian(&cam, &v, &t, &corner, &observed).unwrap().0
            };
            let fd = (eval(1.0) - eval(-1.0)) / (2.0 * h);
            let col = j.column(i);
            assert!(
                (fd - col).norm() < 1e-4 * (1.0 + col.norm()),
                "column {i}: analytic {col:?}, differences {fd:?}"
            );
        }
    }

    /// The Schur-reduced step and marginal covariance equal those of the full dense normal
    /// equations, assembled directly from the corner Jacobians.
    #[test]
    fn the_schur_complement_matches_the_dense_normal_equations() {
        let cam = camera();
        let views: Vec<Isometry3<f64>> = (0..3)
            .map(|k| {
                let k = f64::from(k);
                Isometry3::from_parts(
                    Translation3::new(0.1 * k - 0.1, 0.02 * k, 0.05 * k),
                    UnitQuaternion::from_euler_angles(0.05 * k, -0.2 * k + 0.1, 0.03),
                )
            })
            .collect();
        let tags: BTreeMap<u32, Isometry3<f64>> = (0..4u32)
            .map(|t| {
                let f = f64::from(t);
                (
                    t,
                    Isometry3::from_parts(
                        Translation3::new(0.1 * f - 0.15, 0.05 * f - 0.05, 0.8 + 0.05 * f),
                        UnitQuaternion::from_euler_angles(0.1 * f, 0.2 - 0.1 * f, 0.3 * f),
                    ),
                )
            })
            .collect();
        let sizes: BTreeMap<u32, f64> = (0..4).map(|t| (t, 0.05)).collect();
        let cameras = vec![cam; 3];
        let mut obs = Vec::new();
        for (v, view) in views.iter().enumerate() {
            for (&t, tag) in &tags {
                let corners = tag_corners(0.05).map(|p| {
                    let q = cam.project(&(view * (tag * p))).unwrap();
                    // Observed corners a little off, so that the step is not zero.
                    Point2::new(q.x + 0.3 * (v as f64 - 1.0), q.y - 0.2 * f64::from(t))
                });
                obs.push(Obs {
                    view: v,
                    tag: t,
                    corners,
                });
            }
        }
        let bundle = Bundle {
            cameras: &cameras,
            sizes: &sizes,
            obs: &obs,
            gauge: Gauge::View(0),
        };
        let state = State {
            views: views.iter().map(|v| Some(*v)).collect(),
            tags,
        };
        let n = bundle.normal(&state, f64::INFINITY);
        let (s, rhs, a_inv) = Bundle::reduced(&n, 0.0).unwrap();
        let dt = s.clone().cholesky().unwrap().solve(&rhs);
        // Dense: free views 1, 2 then tags 0..3.
        let (nv, nt) = (n.a.len(), n.c.len());
        let dim = 6 * (nv + nt);
        let mut h = DMatrix::<f64>::zeros(dim, dim);
        let mut g = DVector::<f64>::zeros(dim);
        for o in &obs {
            for (corner, observed) in tag_corners(0.05).iter().zip(&o.corners) {
                let (r, j) = corner_jacobian(
                    &cam,
                    state.views[o.view].as_ref().unwrap(),
                    &state.tags[&o.tag],
                    corner,
                    observed,
                )
                .unwrap();
                let mut row = nalgebra::DMatrix::<f64>::zeros(2, dim);
                if let Some(&vi) = n.view_index.get(&o.view) {
                    row.view_mut((0, 6 * vi), (2, 6))
                        .copy_from(&j.fixed_view::<2, 6>(0, 0));
                }
                let ti = n.tag_index[&o.tag];
                row.view_mut((0, 6 * (nv + ti)), (2, 6))
                    .copy_from(&j.fixed_view::<2, 6>(0, 6));
                h += row.transpose() * &row;
                g -= row.transpose() * DVector::from_column_slice(r.as_slice());
            }
        }
        let h_inv = h.clone().cholesky().unwrap().inverse();
        let full = h.cholesky().unwrap().solve(&g);
        let tags_part = full.rows(6 * nv, 6 * nt);
        assert!(
            (tags_part - &dt).norm() < 1e-9 * (1.0 + dt.norm()),
            "tag steps differ"
        );
        // Back-substituted view steps.
        let mut by_view: Vec<Vector6<f64>> = n.gv.clone();
        for (&(vi, ti), b) in &n.b {
            by_view[vi] -= b * Vector6::from_iterator(dt.rows(6 * ti, 6).iter().copied());
        }
        for vi in 0..nv {
            let step = a_inv[vi] * by_view[vi];
            let dense = full.rows(6 * vi, 6);
            assert!(
                (dense - step).norm() < 1e-9 * (1.0 + step.norm()),
                "view {vi}"
            );
        }
        // The marginal covariance of the tags is S⁻¹.
        let s_inv = s.cholesky().unwrap().inverse();
        let marginal = h_inv.view((6 * nv, 6 * nv), (6 * nt, 6 * nt));
        assert!((marginal - &s_inv).norm() < 1e-9 * s_inv.norm());
    }

    #[test]
    fn huber_weight_and_cost_agree() {
        // The IRLS weight is ρ'(e)/(2e) for the cost ρ(e) of the module.
        for &e in &[0.1, 0.9, 1.5, 7.0] {
            let k = 1.0;
            let d = (huber_cost(e + 1e-7, k) - huber_cost(e - 1e-7, k)) / 2e-7;
            assert!((d / (2.0 * e) - huber_weight(e, k)).abs() < 1e-6);
        }
    }
}
