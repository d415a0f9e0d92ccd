//! Synthetic feature matrices of mixed-skill demonstrations, for benchmarks and
//! tests of the weighting engine (no simulation: latent paths lifted to `D` dims).
//!
//! A point moves in a 2-D workspace from a random start to an object placed at
//! random for each episode, while a further latent coordinate plays the
//! gripper; the object's placement is part of the state, as in robomimic tasks. Three operators share the task:
//! `Better` goes straight and quickly, `Okay` is slower and noisy, `Worse` is
//! slow, noisy, pauses and first takes a detour (a failed attempt it backs out
//! of). The latent path is lifted to `D` dimensions with fixed random Fourier
//! features, so nearby states have nearby features as with a learned encoder.

use ndarray::Array2;

use crate::env::Skill;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Dimension of the latent state.
const LATENT: usize = 5;

/// A synthetic dataset: features, episode ends and each episode's operator.
#[derive(Debug, Clone)]
pub struct SyntheticDemos {
    /// `frames x dim` features.
    pub features: Array2<f32>,
    /// Cumulative episode ends, as in diffusion_policy's `meta/episode_ends`.
    pub episode_ends: Vec<i64>,
    /// Operator of each episode.
    pub skill: Vec<Skill>,
}

/// How hard a synthetic dataset is for the weighting engine: hesitant
/// operators give near-duplicate vertices, few object placements put many
/// episodes through the same states (large, overlapping tolerance balls).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DemoMix {
    /// `>= 0`; 0 is the plain mix. Every step pauses with a further
    /// probability `0.03 * hesitation`, pauses last up to `12 * (1 +
    /// hesitation)` frames, and while paused the hand trembles by 5% of the
    /// operator's jitter per frame (near-duplicates; at 0 pauses repeat exactly).
    pub hesitation: f64,
    /// Number of distinct object placements the episodes draw from (as a lab
    /// resetting a scene to a few set-ups); 0 places the object afresh in
    /// every episode.
    pub placements: usize,
    /// Number of separate scenes the episodes rotate through (episode `e` in
    /// scene `e % scenes`), as a dataset pooled from many labs or tasks
    /// (Open X-Embodiment): each scene's workspace is shifted by
    /// [`SCENE_SPACING`] in the latent space, so scenes share no states and
    /// the density of any one scene stays that of a `frames / scenes` set
    /// (from 64 feature dimensions no augmented edge joins two scenes; at 16
    /// a few chance coincidences of the lift do, 9 of 8,087 at 20k frames).
    /// 0 and 1 are one scene.
    pub scenes: usize,
}

/// Latent distance between neighbouring scenes ([`DemoMix::scenes`]): far
/// beyond any episode's extent, so the lifted features of two scenes are
/// unrelated.
pub const SCENE_SPACING: f64 = 3.0;

/// Latent state per frame: `[x, y, grip, object_x, object_y]`; `place` draws
/// the object's placement after the start; `origin` shifts the episode's
/// whole workspace (its scene).
fn latent_episode(
    skill: Skill,
    place: impl FnOnce(&mut ChaCha8Rng) -> [f64; 2],
    origin: f64,
    hesitation: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<[f64; LATENT]> {
    let noise = Normal::new(0.0, 1.0).expect("valid normal");
    let (speed, jitter, pause_prob) = match skill {
        Skill::Better => (0.045, 0.002, 0.0),
        Skill::Okay => (0.028, 0.006, 0.02),
        Skill::Worse => (0.018, 0.012, 0.06),
    };
    let pause_prob = pause_prob + 0.03 * hesitation;
    let longest_pause = (12.0 * (1.0 + hesitation)).round() as usize;
    let tremor = if hesitation > 0.0 { 0.05 * jitter } else { 0.0 };
    let mut p: [f64; 2] = [
        origin + rng.random_range(-0.2..0.2),
        rng.random_range(-0.2..0.2),
    ];
    let object = place(rng);
    let object = [origin + object[0], object[1]];
    let mut waypoints = Vec::new();
    if skill == Skill::Worse {
        // A failed attempt: overshoot beside the object, then back out and retry.
        waypoints.push([
            object[0] + rng.random_range(-0.4..0.4),
            object[1] + rng.random_range(-0.4..0.4),
        ]);
    }
    waypoints.push(object);
    let mut out = Vec::new();
    let mut grip = 0.0;
    for target in waypoints {
        loop {
            let (dx, dy) = (target[0] - p[0], target[1] - p[1]);
            let dist = (dx * dx + dy * dy).sqrt();
            if dist < speed {
                break;
            }
            if rng.random::<f64>() < pause_prob {
                for _ in 0..rng.random_range(3..longest_pause) {
                    if tremor > 0.0 {
                        p[0] += tremor * noise.sample(rng);
                        p[1] += tremor * noise.sample(rng);
                    }
                    out.push([p[0], p[1], grip, object[0], object[1]]);
                }
            }
            p[0] += speed * dx / dist + jitter * noise.sample(rng);
            p[1] += speed * dy / dist + jitter * noise.sample(rng);
            grip = (1.0 - dist).clamp(0.0, 1.0);
            out.push([p[0], p[1], grip, object[0], object[1]]);
        }
    }
    out.push([object[0], object[1], 1.0, object[0], object[1]]);
    out
}

/// The episodes of a synthetic dataset, whose features are lifted on demand
/// in row blocks ([`SyntheticPlan::features`]), so a dataset larger than
/// memory can be written block by block.
#[derive(Debug, Clone)]
pub struct SyntheticPlan {
    /// Latent state of every frame.
    latent: Vec<[f64; LATENT]>,
    /// Cumulative episode ends, as in diffusion_policy's `meta/episode_ends`.
    pub episode_ends: Vec<i64>,
    /// Operator of each episode.
    pub skill: Vec<Skill>,
    /// Random Fourier frequencies of each feature column.
    freq: Vec<[f64; LATENT]>,
    /// Phase of each feature column.
    phase: Vec<f64>,
}

impl SyntheticPlan {
    /// Plans exactly `frames` frames of `dim`-D features, skills in rotation
    /// better, okay, worse (the last episode absorbs the remainder as a final
    /// pause). `mix` sets how dense the data is ([`DemoMix::default`] for the
    /// plain mix). Deterministic for a given `seed`.
    ///
    /// # Errors
    /// If `frames < 2`, `dim == 0` or the hesitation is negative or not finite.
    pub fn new(frames: usize, dim: usize, seed: u64, mix: &DemoMix) -> Result<Self, PlanError> {
        let hesitation = mix.hesitation;
        if frames < 2 || dim == 0 {
            return Err(PlanError::TooSmall { frames, dim });
        }
        if !(hesitation.is_finite() && hesitation >= 0.0) {
            return Err(PlanError::Hesitation(hesitation));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let place = |rng: &mut ChaCha8Rng| [rng.random_range(0.5..1.5), rng.random_range(0.5..1.5)];
        let placements: Vec<[f64; 2]> = (0..mix.placements).map(|_| place(&mut rng)).collect();
        let object = |rng: &mut ChaCha8Rng| {
            if placements.is_empty() {
                place(rng)
            } else {
                placements[rng.random_range(0..placements.len())]
            }
        };
        let origin = |episode: usize| SCENE_SPACING * (episode % mix.scenes.max(1)) as f64;
        let skills = [Skill::Better, Skill::Okay, Skill::Worse];
        let mut latent: Vec<[f64; LATENT]> = Vec::with_capacity(frames);
        let mut ends = Vec::new();
        let mut skill = Vec::new();
        loop {
            let s = skills[skill.len() % 3];
            let ep = latent_episode(s, object, origin(skill.len()), hesitation, &mut rng);
            if latent.len() + ep.len() > frames {
                break;
            }
            latent.extend(ep);
            ends.push(latent.len() as i64);
            skill.push(s);
        }
        let pad = frames - latent.len();
        if ends.is_empty() {
            let s = Skill::Better;
            let ep = latent_episode(s, object, origin(0), hesitation, &mut rng);
            latent.extend(ep.iter().cycle().take(frames));
            ends.push(frames as i64);
            skill.push(s);
        } else if pad > 0 {
            let last = *latent.last().expect("non-empty");
            latent.extend(std::iter::repeat_n(last, pad));
            *ends.last_mut().expect("non-empty") = frames as i64;
        }
        let normal = Normal::new(0.0, 1.0).expect("valid normal");
        let freq: Vec<[f64; LATENT]> = (0..dim)
            .map(|_| [0.0; LATENT].map(|_: f64| 2.5 * normal.sample(&mut rng)))
            .collect();
        let phase: Vec<f64> = (0..dim)
            .map(|_| rng.random_range(0.0..std::f64::consts::TAU))
            .collect();
        Ok(Self {
            latent,
            episode_ends: ends,
            skill,
            freq,
            phase,
        })
    }

    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.latent.len()
    }

    /// The whole dataset in memory: every frame's features.
    pub fn into_demos(self) -> SyntheticDemos {
        SyntheticDemos {
            features: self.features(0..self.frames()),
            episode_ends: self.episode_ends,
            skill: self.skill,
        }
    }

    /// The features of frames `rows` (`rows.len() x dim`), the same values
    /// whatever blocks they are asked for in.
    pub fn features(&self, rows: std::ops::Range<usize>) -> Array2<f32> {
        let first = rows.start;
        Array2::from_shape_fn((rows.len(), self.freq.len()), |(t, k)| {
            let z = self.latent[first + t];
            let a: f64 = self.freq[k].iter().zip(z).map(|(f, x)| f * x).sum();
            (a + self.phase[k]).sin() as f32
        })
    }
}

/// A synthetic dataset [`SyntheticPlan::new`] cannot plan.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// Fewer than 2 frames or no feature column.
    #[error("synthetic demos need at least 2 frames and 1 dimension (asked for {frames} x {dim})")]
    TooSmall {
        /// The frames asked for.
        frames: usize,
        /// The feature columns asked for.
        dim: usize,
    },
    /// A hesitation that is negative or not finite.
    #[error("hesitation must be a finite number >= 0 (got {0})")]
    Hesitation(f64),
}

/// A whole synthetic dataset in memory: [`SyntheticPlan::new`] with every
/// frame's features.
///
/// # Errors
/// As [`SyntheticPlan::new`].
pub fn mixed_skill_demos(
    frames: usize,
    dim: usize,
    seed: u64,
    mix: &DemoMix,
) -> Result<SyntheticDemos, PlanError> {
    Ok(SyntheticPlan::new(frames, dim, seed, mix)?.into_demos())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_frame_count_and_deterministic() {
        let a = mixed_skill_demos(5000, 8, 3, &DemoMix::default()).unwrap();
        let b = mixed_skill_demos(5000, 8, 3, &DemoMix::default()).unwrap();
        assert_eq!(a.features.nrows(), 5000);
        assert_eq!(*a.episode_ends.last().unwrap(), 5000);
        assert_eq!(a.features, b.features);
        assert!(a.skill.contains(&Skill::Worse));
        assert!(mixed_skill_demos(1, 8, 0, &DemoMix::default()).is_err());
        assert!(mixed_skill_demos(10, 0, 0, &DemoMix::default()).is_err());
        assert!(
            mixed_skill_demos(
                10,
                4,
                0,
                &DemoMix {
                    hesitation: -1.0,
                    ..DemoMix::default()
                }
            )
            .is_err()
        );
    }

    #[test]
    fn hesitation_lengthens_episodes() {
        let calm = mixed_skill_demos(20_000, 4, 5, &DemoMix::default()).unwrap();
        let mix = DemoMix {
            hesitation: 2.0,
            placements: 3,
            scenes: 0,
        };
        let hesitant = mixed_skill_demos(20_000, 4, 5, &mix).unwrap();
        // The same frame budget holds fewer, longer episodes.
        assert!(hesitant.episode_ends.len() * 3 < calm.episode_ends.len() * 2);
        // Every episode ends at one of the three placements.
        let mut goals: Vec<Vec<u32>> = hesitant
            .episode_ends
            .iter()
            .map(|&e| {
                let row = hesitant.features.row(e as usize - 1);
                row.iter().map(|x| x.to_bits()).collect()
            })
            .collect();
        goals.sort();
        goals.dedup();
        assert!(goals.len() <= 3, "{} distinct goals", goals.len());
    }

    #[test]
    fn blocks_of_a_plan_equal_the_whole() {
        let mix = DemoMix {
            scenes: 3,
            ..DemoMix::default()
        };
        let plan = SyntheticPlan::new(3000, 6, 9, &mix).unwrap();
        let whole = plan.features(0..3000);
        let mut rows = Vec::new();
        for start in (0..3000).step_by(700) {
            let block = plan.features(start..(start + 700).min(3000));
            rows.extend(block.iter().copied());
        }
        assert_eq!(rows, whole.iter().copied().collect::<Vec<_>>());
    }

    #[test]
    fn scenes_share_no_states() {
        // No augmented edge of GSR's graph joins two scenes (episode e is in
        // scene e % 3), while edges join the episodes within each scene.
        use gsr_core::{EdgeSearch, Episodes, Features, GsrParams, NoProgress, compute_weights};
        let mix = DemoMix {
            scenes: 3,
            ..DemoMix::default()
        };
        let d = mixed_skill_demos(20_000, 64, 2, &mix).unwrap();
        let ep = Episodes::new(&d.episode_ends, 20_000, None).unwrap();
        let out = compute_weights(
            Features::F32(d.features.view()),
            &ep,
            &GsrParams {
                edges: EdgeSearch::Listed,
                ..GsrParams::paper()
            },
            &NoProgress,
        )
        .unwrap();
        let episode = |v: u32| out.vertices.episode[v as usize];
        let cross = out
            .edges
            .as_ref()
            .unwrap()
            .pairs
            .iter()
            .filter(|&&(u, v)| episode(u) != episode(v));
        let (mut same_scene, mut other_scene) = (0, 0);
        for &(u, v) in cross {
            if episode(u) % 3 == episode(v) % 3 {
                same_scene += 1;
            } else {
                other_scene += 1;
            }
        }
        assert!(
            same_scene > 1000 && other_scene == 0,
            "{same_scene} edges within scenes, {other_scene} across"
        );
        let plain = mixed_skill_demos(20_000, 16, 2, &DemoMix::default()).unwrap();
        let one = mixed_skill_demos(
            20_000,
            16,
            2,
            &DemoMix {
                scenes: 1,
                ..DemoMix::default()
            },
        )
        .unwrap();
        assert_eq!(plain.features, one.features);
    }
}
