//! The view graph and the initial solution.
//!
//! - **Tag poses per view**: each detection's corners are undistorted through its view's camera
//!   and the pose `camera_from_tag` is estimated with `gazemap-vision`'s estimator; both
//!   solutions of the planar ambiguity are kept.
//! - **View graph**: views are linked when they see a common tag; an edge weighs the number of
//!   shared tags. The part connected to the root (the reference view) is solved, the rest is
//!   reported.
//! - **Chaining**: the maximum spanning tree from the root (Prim, heaviest edge first) fixes the
//!   order in which views are placed. A view is placed by weighted Kabsch on the 3-D corners of
//!   every already-placed tag it sees (its own estimate against the world estimate); each corner
//!   weighs `(side_px / depth)²`, the inverse of the depth variance of a tag pose, up to a
//!   constant. For each shared tag the solution (of the view's two) that agrees best with the
//!   world estimate is used, and the fit is redone; tags that still disagree by more than
//!   [`INIT_OUTLIER_M`] are left out of the fit.
//! - **The graph decides the ambiguity**: once every view is placed, each tag's world pose is
//!   chosen among all views' candidates as the one the most views agree with (within
//!   [`CONSENSUS_M`]), and averaged over the views that agree (weighted chordal mean of the
//!   rotations, weighted mean of the centres). Each view is then re-fitted to the averaged tags.

use std::collections::{BTreeMap, BTreeSet};

use gazemap_geometry::{Camera, Frame, PinholeCamera, chordal_mean, kabsch};
use gazemap_vision::{TagPoseParams, estimate_tag_pose_normalized};
use nalgebra::{Isometry3, Point2, Point3, Translation3};

use crate::refine::tag_corners;

/// The root view's camera frame, in which the initial solution is built.
enum Root {}
impl Frame for Root {
    const NAME: &'static str = "root_view";
}

/// Corner disagreement (RMS, metres) beyond which a tag is left out of the Kabsch fit that
/// places a view.
pub(crate) const INIT_OUTLIER_M: f64 = 0.03;

/// Corner disagreement (RMS, metres) within which two views' estimates of a tag agree when the
/// graph decides its pose: wider than [`INIT_OUTLIER_M`], since chained views far from the
/// root carry the errors of the chain; a misdetection or the wrong ambiguous solution is
/// farther off.
pub(crate) const CONSENSUS_M: f64 = 0.08;

/// One detection with its pose candidates in its view's camera frame.
#[derive(Debug, Clone)]
pub(crate) struct PosedDetection {
    pub view: usize,
    pub tag: u32,
    pub corners_px: [Point2<f64>; 4],
    pub side_px: f64,
    /// `camera_from_tag`, the chosen solution first.
    pub candidates: Vec<Isometry3<f64>>,
}

/// The pose candidates of a detection, or `None` for corners the camera cannot undistort or
/// that do not span a quadrilateral.
pub(crate) fn pose_candidates(
    camera: &PinholeCamera,
    tag: u32,
    corners_px: &[Point2<f64>; 4],
    size_m: f64,
) -> Option<Vec<Isometry3<f64>>> {
    let mut normalized = [Point2::origin(); 4];
    for (out, p) in normalized.iter_mut().zip(corners_px) {
        let ray = camera.unproject(p).ok()?;
        *out = Point2::new(ray.x / ray.z, ray.y / ray.z);
    }
    let params = TagPoseParams {
        refine_every_minimum: true,
        ..TagPoseParams::default()
    };
    let pose = estimate_tag_pose_normalized::<Camera>(tag, &normalized, size_m, &params).ok()?;
    let mut out = vec![*pose.camera_from_tag.isometry()];
    if let Some((alt, _)) = pose.alternative {
        out.push(*alt.isometry());
    }
    Some(out)
}

/// RMS distance between the corners of two poses of a tag.
pub(crate) fn corner_distance(a: &Isometry3<f64>, b: &Isometry3<f64>, size_m: f64) -> f64 {
    let c = tag_corners(size_m);
    (c.iter()
        .map(|p| (a * p - b * p).norm_squared())
        .sum::<f64>()
        / 4.0)
        .sqrt()
}

/// The views reachable from `root` through shared tags, and the order (with parent) in which the
/// maximum spanning tree reaches them.
pub(crate) fn spanning_order(
    views_tags: &[BTreeSet<u32>],
    root: usize,
) -> Vec<(usize, Option<usize>)> {
    let n = views_tags.len();
    let mut placed = vec![false; n];
    let mut order = vec![(root, None)];
    placed[root] = true;
    loop {
        let mut best: Option<(usize, usize, usize)> = None; // (weight, child, parent)
        for (child, tags) in views_tags.iter().enumerate() {
            if placed[child] || tags.is_empty() {
                continue;
            }
            for &(parent, _) in &order {
                let w = tags.intersection(&views_tags[parent]).count();
                if w > 0 && best.is_none_or(|(bw, bc, _)| w > bw || (w == bw && child < bc)) {
                    best = Some((w, child, parent));
                }
            }
        }
        let Some((_, child, parent)) = best else {
            break;
        };
        placed[child] = true;
        order.push((child, Some(parent)));
    }
    order
}

/// The initial solution in the root view's camera frame `R`: `root_from_view` for each placed
/// view and `root_from_tag` for each tag, plus the detections found inconsistent.
pub(crate) struct Initial {
    pub world_from_view: BTreeMap<usize, Isometry3<f64>>,
    pub world_from_tag: BTreeMap<u32, Isometry3<f64>>,
    /// (detection index, corner disagreement in metres): left out of the averages; the
    /// refinement's robust loss and rejection decide about them.
    #[allow(dead_code)]
    pub inconsistent: Vec<(usize, f64)>,
}

fn weights(d: &PosedDetection, pose: &Isometry3<f64>) -> f64 {
    let depth = pose.translation.vector.z.max(1e-3);
    (d.side_px / depth).powi(2)
}

/// Weighted Kabsch of `world_from_view` from pairs (view-frame corners, world-frame corners).
/// A tag's corners in a view's frame, in the world frame, and their weight.
type CornerPair = ([Point3<f64>; 4], [Point3<f64>; 4], f64);

/// A tag's candidates per view: (detection, world-frame candidates, weight).
type Candidates = Vec<(usize, Vec<Isometry3<f64>>, f64)>;

fn fit(pairs: &[CornerPair]) -> Option<Isometry3<f64>> {
    let mut source = Vec::new();
    let mut target = Vec::new();
    let mut w = Vec::new();
    for (a, b, weight) in pairs {
        source.extend_from_slice(a);
        target.extend_from_slice(b);
        w.extend(std::iter::repeat_n(*weight, 4));
    }
    let alignment = kabsch::<Root, Camera>(&source, &target, Some(&w)).ok()?;
    Some(*alignment.b_from_a.isometry())
}

/// Chains the views from `root` and lets the graph decide each tag's ambiguity.
pub(crate) fn initial_solution(
    detections: &[PosedDetection],
    sizes: &BTreeMap<u32, f64>,
    order: &[(usize, Option<usize>)],
) -> Initial {
    let mut by_view: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (i, d) in detections.iter().enumerate() {
        by_view.entry(d.view).or_default().push(i);
    }
    let mut world_from_view: BTreeMap<usize, Isometry3<f64>> = BTreeMap::new();
    // Current world estimate of each tag (from the first view that placed it, with the
    // candidate later views agree with).
    let mut world_tag: BTreeMap<u32, Vec<Isometry3<f64>>> = BTreeMap::new();
    for &(view, parent) in order {
        let dets = by_view.get(&view).cloned().unwrap_or_default();
        let pose = if parent.is_none() {
            Isometry3::identity()
        } else {
            let mut estimate: Option<Isometry3<f64>> = None;
            let mut excluded: BTreeSet<u32> = BTreeSet::new();
            for _round in 0..3 {
                let mut pairs = Vec::new();
                let mut tags_used = Vec::new();
                for &i in &dets {
                    let d = &detections[i];
                    let Some(world) = world_tag.get(&d.tag) else {
                        continue;
                    };
                    if excluded.contains(&d.tag) {
                        continue;
                    }
                    let size = sizes[&d.tag];
                    // The candidate pair that agrees best under the current estimate (the
                    // chosen solutions before there is one).
                    let (cv, cw) = match &estimate {
                        None => (d.candidates[0], world[0]),
                        Some(e) => {
                            let mut best = (f64::INFINITY, d.candidates[0], world[0]);
                            for c in &d.candidates {
                                for w in world {
                                    let dist = corner_distance(&(e * c), w, size);
                                    if dist < best.0 {
                                        best = (dist, *c, *w);
                                    }
                                }
                            }
                            (best.1, best.2)
                        }
                    };
                    let corners = tag_corners(size);
                    pairs.push((
                        corners.map(|p| cv * p),
                        corners.map(|p| cw * p),
                        weights(d, &cv),
                    ));
                    tags_used.push((d.tag, cv, cw, size));
                }
                let Some(e) = fit(&pairs) else { break };
                estimate = Some(e);
                // Leave out the worst tag when it disagrees (and others remain).
                let worst = tags_used
                    .iter()
                    .map(|(t, cv, cw, s)| (*t, corner_distance(&(e * cv), cw, *s)))
                    .max_by(|a, b| a.1.total_cmp(&b.1));
                match worst {
                    Some((t, dist)) if dist > INIT_OUTLIER_M && tags_used.len() > 1 => {
                        excluded.insert(t);
                    }
                    _ => {}
                }
            }
            match estimate {
                Some(e) => e,
                None => continue,
            }
        };
        world_from_view.insert(view, pose);
        for &i in &dets {
            let d = &detections[i];
            let size = sizes[&d.tag];
            let transformed: Vec<Isometry3<f64>> = d.candidates.iter().map(|c| pose * c).collect();
            match world_tag.get_mut(&d.tag) {
                None => {
                    world_tag.insert(d.tag, transformed);
                }
                Some(world) if world.len() > 1 => {
                    // Keep the world candidate this view agrees with.
                    let best = world
                        .iter()
                        .min_by(|a, b| {
                            let da = transformed
                                .iter()
                                .map(|c| corner_distance(a, c, size))
                                .fold(f64::INFINITY, f64::min);
                            let db = transformed
                                .iter()
                                .map(|c| corner_distance(b, c, size))
                                .fold(f64::INFINITY, f64::min);
                            da.total_cmp(&db)
                        })
                        .copied()
                        .expect("non-empty");
                    *world = vec![best];
                }
                Some(_) => {}
            }
        }
    }
    // The graph decides: per tag, the candidate most views agree with.
    let mut per_tag: BTreeMap<u32, Candidates> = BTreeMap::new();
    for (i, d) in detections.iter().enumerate() {
        if let Some(pose) = world_from_view.get(&d.view) {
            let cands: Vec<_> = d.candidates.iter().map(|c| pose * c).collect();
            per_tag
                .entry(d.tag)
                .or_default()
                .push((i, cands, weights(d, &d.candidates[0])));
        }
    }
    let mut world_from_tag = BTreeMap::new();
    let mut inconsistent = Vec::new();
    for (&tag, list) in &per_tag {
        let size = sizes[&tag];
        let mut best: Option<(usize, f64, Isometry3<f64>)> = None;
        for (_, cands, _) in list {
            for anchor in cands {
                let support: Vec<f64> = list
                    .iter()
                    .map(|(_, other, _)| {
                        other
                            .iter()
                            .map(|c| corner_distance(anchor, c, size))
                            .fold(f64::INFINITY, f64::min)
                    })
                    .collect();
                let count = support.iter().filter(|&&d| d < CONSENSUS_M).count();
                let spread: f64 = support.iter().map(|d| d.min(CONSENSUS_M)).sum();
                if best
                    .as_ref()
                    .is_none_or(|(c, s, _)| count > *c || (count == *c && spread < *s))
                {
                    best = Some((count, spread, *anchor));
                }
            }
        }
        let Some((_, _, anchor)) = best else { continue };
        let mut rotations = Vec::new();
        let mut centres = Vec::new();
        let mut ws = Vec::new();
        for (i, cands, w) in list {
            let (dist, pick) = cands
                .iter()
                .map(|c| (corner_distance(&anchor, c, size), *c))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .expect("non-empty");
            if dist < CONSENSUS_M {
                rotations.push(pick.rotation);
                centres.push(pick.translation.vector);
                ws.push(*w);
            } else {
                inconsistent.push((*i, dist));
            }
        }
        let total: f64 = ws.iter().sum();
        let rotation = chordal_mean(&rotations, Some(&ws)).unwrap_or(anchor.rotation);
        let centre = centres
            .iter()
            .zip(&ws)
            .fold(nalgebra::Vector3::zeros(), |acc, (c, w)| acc + c * *w)
            / total;
        world_from_tag.insert(
            tag,
            Isometry3::from_parts(Translation3::from(centre), rotation),
        );
    }
    // Re-fit every non-root view to the averaged tags.
    let bad: BTreeSet<usize> = inconsistent.iter().map(|(i, _)| *i).collect();
    let root = order.first().map(|(v, _)| *v);
    for (&view, pose) in world_from_view.iter_mut() {
        if Some(view) == root {
            continue;
        }
        let mut pairs = Vec::new();
        for &i in by_view.get(&view).map(Vec::as_slice).unwrap_or(&[]) {
            if bad.contains(&i) {
                continue;
            }
            let d = &detections[i];
            let Some(w) = world_from_tag.get(&d.tag) else {
                continue;
            };
            let size = sizes[&d.tag];
            let c = d
                .candidates
                .iter()
                .min_by(|a, b| {
                    corner_distance(&(*pose * *a), w, size).total_cmp(&corner_distance(
                        &(*pose * *b),
                        w,
                        size,
                    ))
                })
                .expect("non-empty");
            let corners = tag_corners(size);
            pairs.push((
                corners.map(|p| c * p),
                corners.map(|p| w * p),
                weights(d, c),
            ));
        }
        if let Some(e) = fit(&pairs) {
            *pose = e;
        }
    }
    Initial {
        world_from_view,
        world_from_tag,
        inconsistent,
    }
}
