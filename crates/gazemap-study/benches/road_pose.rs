//! Criterion bench of the road-ahead pose of `road-anchored` and `offset` normalization
//! (`pose_norm.rs`): the per-frame cost of a stream's update (push a pose, then follow the road
//! pose with `track`) against a full search (`estimate`) on the same state, on a seeded
//! drive-like sequence of head poses: 10 minutes at 30 fps, mostly on the road ahead (yaw and
//! pitch within ~2° of it), a glance away every few seconds (mirrors, cluster, radio: 10–60°).
//!
//! `cargo bench -p gazemap-study --bench road_pose`

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use gazemap_geometry::HeadPose;
use gazemap_study::pose_norm::RoadPoseEstimator;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// `[x, y, z, pitch, yaw, roll]` (metres, radians) of a drive-like sequence.
fn drive(frames: usize, seed: u64) -> Vec<HeadPose> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let road = Normal::new(0.0, 2f64.to_radians()).unwrap();
    let mut out = Vec::with_capacity(frames);
    let mut glance: Option<(usize, f64, f64)> = None;
    for _ in 0..frames {
        glance = match glance {
            Some((left, y, p)) if left > 0 => Some((left - 1, y, p)),
            _ if rng.random::<f64>() < 1.0 / 150.0 => Some((
                rng.random_range(15..40),
                rng.random_range(-60f64..60.0).to_radians(),
                rng.random_range(-30f64..5.0).to_radians(),
            )),
            _ => None,
        };
        let (yaw, pitch) = glance.map_or((0.0, 0.0), |(_, y, p)| (y, p));
        out.push(HeadPose::from_array([
            0.01 * road.sample(&mut rng),
            0.01 * road.sample(&mut rng),
            0.7 + 0.01 * road.sample(&mut rng),
            pitch + road.sample(&mut rng) * 0.5,
            yaw + road.sample(&mut rng),
            0.3 * road.sample(&mut rng),
        ]));
    }
    out
}

fn road_pose(c: &mut Criterion) {
    let poses = drive(18_000, 7);
    let (warm, next) = poses.split_at(17_000);
    let mut state = RoadPoseEstimator::default();
    for p in warm {
        state.push(p);
        state.track();
    }
    let mut group = c.benchmark_group("road_pose");
    group.bench_function("full search (estimate), 17k frames", |b| {
        b.iter(|| state.estimate())
    });
    // A batch of 1000 stream frames on the warmed state; Criterion reports per batch.
    group.bench_function("stream update (push + track) x1000 frames", |b| {
        b.iter_batched(
            || state.clone(),
            |mut s| {
                for p in next {
                    s.push(p);
                    s.track();
                }
                s
            },
            BatchSize::LargeInput,
        )
    });
    group.finish();
}

criterion_group!(benches, road_pose);
criterion_main!(benches);
