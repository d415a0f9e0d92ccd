//! The environment and policy interfaces shared by tasks, operators and
//! learned policies.

/// Named per-step observation arrays (low-dim state), in a fixed key order,
/// and the camera frames a policy asked for.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Observation {
    /// `(key, values)` pairs; every step of a task has the same keys and widths.
    pub keys: Vec<(&'static str, Vec<f32>)>,
    /// `(image key, frame)` pairs: filled by the rollout for policies that
    /// see cameras ([`Policy::image_keys`]), empty otherwise.
    pub images: Vec<(String, Image)>,
}

/// One camera frame: `height x width x channels` uint8, row-major (HWC, as
/// robomimic stores frames).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Image {
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// Values per pixel (3 for RGB).
    pub channels: usize,
    /// `height * width * channels` values.
    pub pixels: Vec<u8>,
}

impl Observation {
    /// Values of `key`, if the observation has it.
    pub fn try_get(&self, key: &str) -> Option<&[f32]> {
        self.keys
            .iter()
            .find(|(k, _)| *k == key)
            .map(|(_, v)| v.as_slice())
    }

    /// Values of `key`, for a task's own operators, which know its keys.
    ///
    /// # Panics
    /// If the task has no such key (a programming error in a task or operator;
    /// inputs from users go through [`crate::ObsLayout`], which reports it).
    pub fn get(&self, key: &str) -> &[f32] {
        self.try_get(key)
            .unwrap_or_else(|| panic!("observation has no key {key}"))
    }

    /// The frame of image key `key`, if the observation has it.
    pub fn try_image(&self, key: &str) -> Option<&Image> {
        self.images.iter().find(|(k, _)| k == key).map(|(_, v)| v)
    }

    /// All values concatenated in key order.
    pub fn flat(&self) -> Vec<f32> {
        self.keys
            .iter()
            .flat_map(|(_, v)| v.iter().copied())
            .collect()
    }
}

/// What one step returns.
#[derive(Debug, Clone, PartialEq)]
pub struct StepResult {
    /// Observation after the step.
    pub obs: Observation,
    /// Whether the task is solved in the new state.
    pub success: bool,
}

/// A task instance. `reset` draws the initial state from the seed, so a
/// rollout is a deterministic function of the seed and the policy.
pub trait Env: Send {
    /// Starts a new episode from the initial state drawn from `seed`.
    fn reset(&mut self, seed: u64) -> Observation;
    /// Applies `action` (each component clipped to [-1, 1]) for one step.
    fn step(&mut self, action: &[f32]) -> StepResult;
    /// Number of action components.
    fn action_dim(&self) -> usize;
    /// Step limit of an episode.
    fn horizon(&self) -> usize;
    /// A small RGB rendering (`size x size x 3`, row-major) of the current
    /// state, seen by `camera`.
    fn render(&self, camera: Camera, size: usize) -> Vec<u8>;
}

/// The cameras of the built-in tasks, named as robomimic's image datasets
/// name theirs: a fixed view of the whole scene, and one that moves with the
/// gripper (or the point, in the maze) and shows its surroundings close up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Camera {
    /// The fixed front view of the whole scene.
    Agentview,
    /// The close-up view that follows the gripper.
    EyeInHand,
}

impl Camera {
    /// Both cameras, the fixed view first.
    pub const ALL: [Camera; 2] = [Camera::Agentview, Camera::EyeInHand];

    /// The short name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Camera::Agentview => "agentview",
            Camera::EyeInHand => "eye_in_hand",
        }
    }

    /// The observation key of its frames (robomimic's names).
    pub fn image_key(self) -> &'static str {
        match self {
            Camera::Agentview => "agentview_image",
            Camera::EyeInHand => "robot0_eye_in_hand_image",
        }
    }

    /// The camera whose frames are stored under `key` ([`Camera::image_key`]).
    pub fn from_image_key(key: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.image_key() == key)
    }
}

/// Anything that acts: scripted operators and learned policies alike.
pub trait Policy: Send {
    /// Prepares for a new episode (operators draw their quirks from `seed`).
    fn reset(&mut self, seed: u64);
    /// The action for `obs`, one value per action component in [-1, 1].
    fn act(&mut self, obs: &Observation) -> Vec<f32>;
    /// The camera frames the policy sees (none by default): a rollout
    /// renders them into every observation it hands to [`Policy::act`].
    fn image_keys(&self) -> Vec<crate::ImageKey> {
        Vec::new()
    }
    /// What each action of the episode so far was, judged in hindsight
    /// (a failed grasp is known as one only when it fails): the ground
    /// truth a scripted operator keeps of its own waste, against which
    /// weights are measured. `None` for policies that do not know.
    fn step_labels(&self) -> Option<Vec<StepLabel>> {
        None
    }
}

/// What a scripted operator's action was for: progress, or one of the
/// kinds of waste that GSR should weigh down. Stored per frame in the
/// datasets `gsr gen` writes (`data/demo_<i>/step_labels`, these codes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[repr(u8)]
pub enum StepLabel {
    /// A step of the route the demo took to success.
    Progress = 0,
    /// Standing still while deciding (a hesitation).
    Pause = 1,
    /// Part of an attempt that failed and was abandoned (a grasp that
    /// missed or slipped, a box put down off target), retried after.
    FailedAttempt = 2,
    /// A detour the task did not need (a dead end entered and left).
    Detour = 3,
}

impl StepLabel {
    /// Every label, in code order.
    pub const ALL: [StepLabel; 4] = [
        Self::Progress,
        Self::Pause,
        Self::FailedAttempt,
        Self::Detour,
    ];

    /// The label stored as `code`.
    pub fn from_code(code: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|l| *l as u8 == code)
    }

    /// The label as tables name it: `progress`, `pause`, `failed attempt`,
    /// `detour`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Progress => "progress",
            Self::Pause => "pause",
            Self::FailedAttempt => "failed attempt",
            Self::Detour => "detour",
        }
    }

    /// Whether the step was waste (anything but progress).
    pub fn is_waste(self) -> bool {
        self != Self::Progress
    }
}

/// Skill level of a scripted operator (robomimic's multi-human categories).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Skill {
    /// Clean and quick.
    Better,
    /// Slower, small noise.
    Okay,
    /// Slow, noisy, hesitations, detours, failed attempts followed by retries.
    Worse,
}

impl Skill {
    /// All skill levels, best first.
    pub const ALL: [Skill; 3] = [Skill::Better, Skill::Okay, Skill::Worse];

    /// The lowercase name used in datasets and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Skill::Better => "better",
            Skill::Okay => "okay",
            Skill::Worse => "worse",
        }
    }

    /// Parses a name given by [`Skill::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }
}

/// Clips an action to [-1, 1] component-wise (NaN becomes 0).
pub fn clip_action(action: &[f32]) -> Vec<f32> {
    action
        .iter()
        .map(|&a| if a.is_nan() { 0.0 } else { a.clamp(-1.0, 1.0) })
        .collect()
}

impl Env for Box<dyn Env> {
    fn reset(&mut self, seed: u64) -> Observation {
        (**self).reset(seed)
    }
    fn step(&mut self, action: &[f32]) -> StepResult {
        (**self).step(action)
    }
    fn action_dim(&self) -> usize {
        (**self).action_dim()
    }
    fn horizon(&self) -> usize {
        (**self).horizon()
    }
    fn render(&self, camera: Camera, size: usize) -> Vec<u8> {
        (**self).render(camera, size)
    }
}

impl Policy for Box<dyn Policy> {
    fn reset(&mut self, seed: u64) {
        (**self).reset(seed)
    }
    fn act(&mut self, obs: &Observation) -> Vec<f32> {
        (**self).act(obs)
    }
    fn image_keys(&self) -> Vec<crate::ImageKey> {
        (**self).image_keys()
    }
    fn step_labels(&self) -> Option<Vec<StepLabel>> {
        (**self).step_labels()
    }
}
