//! A trained policy acting in a task: it keeps the last `obs_horizon`
//! observations, predicts `pred_horizon` actions and executes the first
//! `action_horizon` of them before predicting again (receding horizon).
//! An image policy keeps its cameras' frames the same way, each cropped at
//! the centre as its training frames were cropped at random; a policy with
//! frozen encoders embeds each frame as it arrives and keeps the embedding.

use std::collections::VecDeque;

use burn::prelude::*;
use gsr_env::{Image, ImageKey, LayoutError, Observation, Policy};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::checkpoint::Checkpoint;
use crate::policies::images::{FramePrep, ObsBatch, crop};

/// A [`Checkpoint`] as a [`gsr_env::Policy`].
#[derive(Debug, Clone)]
pub struct Agent {
    checkpoint: Checkpoint,
    device: Device,
    history: VecDeque<Vec<f32>>,
    /// Per step of the history, per camera, the prepared frame.
    frames: VecDeque<Vec<Vec<f32>>>,
    /// How frames are cropped and scaled (image policies).
    prep: Option<FramePrep>,
    queue: VecDeque<Vec<f32>>,
    /// Sampling noise (Diffusion Policy), reseeded by `reset`.
    rng: ChaCha8Rng,
}

impl Agent {
    /// An agent running `checkpoint` on the CPU.
    pub fn new(checkpoint: Checkpoint) -> Self {
        let c = &checkpoint.config;
        let prep = match &c.policy.vision {
            Some(vision) if !c.image_keys.is_empty() => {
                Some(FramePrep::of(vision, &c.image_keys).expect("a loaded checkpoint's crop fits"))
            }
            _ => None,
        };
        Self {
            checkpoint,
            device: crate::device::compute_device(),
            history: VecDeque::new(),
            frames: VecDeque::new(),
            prep,
            queue: VecDeque::new(),
            rng: ChaCha8Rng::seed_from_u64(0),
        }
    }

    /// The checkpoint.
    pub fn checkpoint(&self) -> &Checkpoint {
        &self.checkpoint
    }

    /// Checks that a task's observations carry every key of the checkpoint's
    /// layout with its width (call before a rollout: [`Policy::act`] cannot
    /// report an error).
    pub fn check(&self, obs: &Observation) -> Result<(), LayoutError> {
        self.assemble(obs).map(|_| ())
    }

    /// The low-dim row and the camera frames of `obs`, checked.
    fn assemble<'a>(
        &self,
        obs: &'a Observation,
    ) -> Result<(Vec<f32>, Vec<&'a Image>), LayoutError> {
        let c = &self.checkpoint.config;
        let x = c.obs_layout.assemble_obs(obs)?;
        let images = c
            .image_keys
            .iter()
            .map(|k| k.frame(obs))
            .collect::<Result<_, _>>()?;
        Ok((x, images))
    }

    /// The cameras the checkpoint sees.
    pub fn image_keys(&self) -> &[ImageKey] {
        &self.checkpoint.config.image_keys
    }

    /// The next action for one observation given as the checkpoint's keys
    /// concatenated in its order (the layout's raw values, checked) and one
    /// frame per camera of [`Agent::image_keys`], in that order (checked):
    /// keeps the history (the first observation after a reset fills it), and
    /// predicts a new chunk whenever the executed part of the last one is
    /// used up. Actions are clipped to the range of the training actions.
    pub fn act_flat(&mut self, x: Vec<f32>, images: &[&Image]) -> Result<Vec<f32>, LayoutError> {
        let c = &self.checkpoint.config;
        c.obs_layout.check_flat(&x)?;
        let keys = &c.image_keys;
        if images.len() != keys.len() {
            return Err(LayoutError::MissingImage {
                key: keys
                    .get(images.len())
                    .map_or_else(|| "(none)".into(), |k| k.name.clone()),
                got: format!("{} frames for {} cameras", images.len(), keys.len()),
            });
        }
        for (key, image) in keys.iter().zip(images) {
            key.check(image)?;
        }
        Ok(self.act_checked(x, images))
    }

    fn act_checked(&mut self, mut x: Vec<f32>, images: &[&Image]) -> Vec<f32> {
        if let Some(frozen) = &self.checkpoint.frozen {
            let frames: Vec<&[u8]> = images.iter().map(|i| i.pixels.as_slice()).collect();
            let embedded = frozen
                .embed_one(&frames, &self.device)
                .unwrap_or_else(|e| panic!("frames checked against their keys: {e}"));
            x.extend(embedded);
        }
        self.checkpoint.config.obs_norm.apply(&mut x);
        let horizon = self.checkpoint.config.policy.horizons.obs;
        let frames: Vec<Vec<f32>> = match &self.prep {
            Some(prep) => self
                .checkpoint
                .config
                .image_keys
                .iter()
                .zip(images)
                .map(|(key, image)| {
                    let mut out = vec![0.0; prep.len(key)];
                    prep.write(&image.pixels, key, crop::centre(key, prep.crop), &mut out);
                    out
                })
                .collect(),
            None => Vec::new(),
        };
        if self.history.is_empty() {
            self.history.extend(std::iter::repeat_n(x, horizon));
            self.frames.extend(std::iter::repeat_n(frames, horizon));
        } else {
            self.history.pop_front();
            self.history.push_back(x);
            self.frames.pop_front();
            self.frames.push_back(frames);
        }
        if self.queue.is_empty() {
            let chunk = self.predict();
            let n = self
                .checkpoint
                .config
                .policy
                .horizons
                .action
                .clamp(1, chunk.len());
            self.queue.extend(chunk.into_iter().take(n));
        }
        self.queue.pop_front().expect("queue refilled")
    }

    /// Predicts the next action chunk (de-normalised) from the history.
    pub fn predict(&mut self) -> Vec<Vec<f32>> {
        let c = &self.checkpoint.config;
        let t = c.policy.horizons.obs;
        let flat: Vec<f32> = self.history.iter().flatten().copied().collect();
        let low = (c.obs_dim > 0).then(|| {
            Tensor::<2>::from_data(TensorData::new(flat, [1, c.obs_dim * t]), &self.device)
        });
        let images = match &self.prep {
            Some(prep) => (0..c.image_keys.len())
                .map(|camera| {
                    let key = &c.image_keys[camera];
                    let values: Vec<f32> = self
                        .frames
                        .iter()
                        .flat_map(|step| step[camera].iter().copied())
                        .collect();
                    let shape = [t, key.channels, prep.crop[0], prep.crop[1]];
                    Tensor::<4>::from_data(TensorData::new(values, shape), &self.device)
                })
                .collect(),
            None => Vec::new(),
        };
        let batch = ObsBatch {
            low,
            images,
            batch: 1,
        };
        let out = self
            .checkpoint
            .model
            .predict(batch, &mut self.rng)
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 output");
        out.chunks(c.action_dim)
            .map(|a| {
                let mut a = a.to_vec();
                c.action_norm.invert(&mut a);
                a
            })
            .collect()
    }
}

impl Policy for Agent {
    fn reset(&mut self, seed: u64) {
        self.history.clear();
        self.frames.clear();
        self.queue.clear();
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }

    /// # Panics
    /// If `obs` does not fit the checkpoint's layout: check the task's
    /// observations with [`Agent::check`] before a rollout.
    fn act(&mut self, obs: &Observation) -> Vec<f32> {
        let (x, images) = self
            .assemble(obs)
            .unwrap_or_else(|e| panic!("unchecked observation: {e}"));
        self.act_checked(x, &images)
    }

    fn image_keys(&self) -> Vec<ImageKey> {
        self.checkpoint.config.image_keys.clone()
    }
}
