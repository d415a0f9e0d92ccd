//! Demonstrations as training samples: the last `obs_horizon` observations
//! (padded with the first at an episode's start) and the next `pred_horizon`
//! actions (padded with the last at its end), as in Diffusion Policy.
//! Camera frames stay uint8 and are shared, not copied per sample: a
//! sample records which frame each step of its history shows.

use std::sync::Arc;

use gsr_env::ImageKey;

use crate::error::LearnError;
use crate::normalize::MinMax;

/// One episode: per frame, the flattened observation and the action.
pub type EpisodeRows = (Vec<Vec<f32>>, Vec<Vec<f32>>);

/// Every frame of one camera, the episodes one after the other.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFrames {
    /// The image key and its frame size.
    pub key: ImageKey,
    /// `frames x height x width x channels` uint8 (HWC frames).
    pub pixels: Arc<Vec<u8>>,
}

impl CameraFrames {
    /// Values per frame.
    pub fn frame_len(&self) -> usize {
        self.key.height * self.key.width * self.key.channels
    }

    /// Frame `i` (counting over all episodes).
    pub fn frame(&self, i: usize) -> &[u8] {
        let n = self.frame_len();
        &self.pixels[i * n..(i + 1) * n]
    }
}

/// Demonstrations: per episode, per frame, the flattened observation and
/// the action, and the frames of the cameras the policy sees.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DemoSet {
    /// `episodes[e].0[t]`: observation of frame `t`; `.1[t]`: its action.
    pub episodes: Vec<EpisodeRows>,
    /// One entry per camera, its frames in the order of `episodes`.
    pub cameras: Vec<CameraFrames>,
}

impl DemoSet {
    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.episodes
            .first()
            .and_then(|e| e.0.first())
            .map_or(0, Vec::len)
    }

    /// Action width.
    pub fn action_dim(&self) -> usize {
        self.episodes
            .first()
            .and_then(|e| e.1.first())
            .map_or(0, Vec::len)
    }

    /// Total frames.
    pub fn frames(&self) -> usize {
        self.episodes.iter().map(|e| e.1.len()).sum()
    }

    /// The cameras' keys and frame sizes, in order.
    pub fn image_keys(&self) -> Vec<ImageKey> {
        self.cameras.iter().map(|c| c.key.clone()).collect()
    }

    /// Checks shapes, naming the first episode and frame at fault.
    pub fn validate(&self) -> Result<(), LearnError> {
        if self.frames() == 0 {
            return Err(LearnError::Data("no frames to train on".into()));
        }
        let (od, ad) = (self.obs_dim(), self.action_dim());
        for (e, (obs, act)) in self.episodes.iter().enumerate() {
            if obs.len() != act.len() {
                return Err(LearnError::Data(format!(
                    "episode {e}: {} observations but {} actions",
                    obs.len(),
                    act.len()
                )));
            }
            if let Some(t) = obs
                .iter()
                .position(|o| o.len() != od || o.iter().any(|v| !v.is_finite()))
            {
                return Err(LearnError::Data(format!(
                    "episode {e} frame {t}: observation is not {od} finite values"
                )));
            }
            if let Some(t) = act
                .iter()
                .position(|a| a.len() != ad || a.iter().any(|v| !v.is_finite()))
            {
                return Err(LearnError::Data(format!(
                    "episode {e} frame {t}: action is not {ad} finite values"
                )));
            }
        }
        for (i, camera) in self.cameras.iter().enumerate() {
            let k = &camera.key;
            if self.cameras[..i].iter().any(|c| c.key.name == k.name) {
                return Err(LearnError::Data(format!(
                    "camera '{}' is given twice",
                    k.name
                )));
            }
            if camera.frame_len() == 0 || camera.pixels.len() != self.frames() * camera.frame_len()
            {
                return Err(LearnError::Data(format!(
                    "camera '{}': {} values are not {} frames of {}x{}x{}",
                    k.name,
                    camera.pixels.len(),
                    self.frames(),
                    k.height,
                    k.width,
                    k.channels
                )));
            }
        }
        Ok(())
    }
}

/// Normalised training samples, one per frame, in frame order.
#[derive(Debug, Clone, PartialEq)]
pub struct Samples {
    /// `frames x (obs_horizon * obs_dim)`, row-major.
    pub obs: Vec<f32>,
    /// `frames x (pred_horizon * action_dim)`, row-major.
    pub actions: Vec<f32>,
    /// Width of one observation row.
    pub obs_width: usize,
    /// Width of one action-chunk row.
    pub action_width: usize,
    /// `frames x obs_horizon`: the frame (counting over all episodes) each
    /// step of a sample's history shows, oldest first.
    pub history: Vec<u32>,
    /// The cameras' frames (shared with the demos).
    pub cameras: Vec<CameraFrames>,
}

impl Samples {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.len_from_actions()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Builds the samples of `demos` with the given horizons and normalisers.
    pub fn build(
        demos: &DemoSet,
        obs_horizon: usize,
        pred_horizon: usize,
        obs_norm: &MinMax,
        act_norm: &MinMax,
    ) -> Self {
        let (od, ad) = (demos.obs_dim(), demos.action_dim());
        let mut obs = Vec::with_capacity(demos.frames() * obs_horizon * od);
        let mut actions = Vec::with_capacity(demos.frames() * pred_horizon * ad);
        let mut history = Vec::with_capacity(demos.frames() * obs_horizon);
        let mut first = 0;
        for (o, a) in &demos.episodes {
            let n = o.len();
            for t in 0..n {
                for h in 0..obs_horizon {
                    let src = (t + h + 1).saturating_sub(obs_horizon);
                    let mut row = o[src].clone();
                    obs_norm.apply(&mut row);
                    obs.extend(row);
                    history.push((first + src) as u32);
                }
                for h in 0..pred_horizon {
                    let mut row = a[(t + h).min(n - 1)].clone();
                    act_norm.apply(&mut row);
                    actions.extend(row);
                }
            }
            first += n;
        }
        Self {
            obs,
            actions,
            obs_width: obs_horizon * od,
            action_width: pred_horizon * ad,
            history,
            cameras: demos.cameras.clone(),
        }
    }

    /// Observations per sample.
    pub fn obs_horizon(&self) -> usize {
        self.history.len() / self.len_from_actions().max(1)
    }

    /// Number of samples, counted by action chunks (defined even when the
    /// observations have no low-dim values).
    fn len_from_actions(&self) -> usize {
        self.actions.len() / self.action_width.max(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn history_and_chunks_are_padded_at_episode_edges() {
        let demos = DemoSet {
            episodes: vec![(
                vec![vec![0.0], vec![1.0], vec![2.0]],
                vec![vec![10.0], vec![11.0], vec![12.0]],
            )],
            cameras: Vec::new(),
        };
        let id = MinMax {
            lo: vec![-1.0],
            hi: vec![1.0],
        };
        let s = Samples::build(&demos, 2, 2, &id, &id);
        assert_eq!(s.obs, vec![0.0, 0.0, 0.0, 1.0, 1.0, 2.0]);
        assert_eq!(s.actions, vec![10.0, 11.0, 11.0, 12.0, 12.0, 12.0]);
        assert_eq!(s.len(), 3);
        assert_eq!(s.history, vec![0, 0, 0, 1, 1, 2]);
        assert_eq!(s.obs_horizon(), 2);
    }
}
