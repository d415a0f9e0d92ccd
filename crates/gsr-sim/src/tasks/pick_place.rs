//! Pick and place with contact physics (rapier2d), seen from the side.
//!
//! A two-finger gripper (kinematic fingers) must grasp a box resting on a
//! table, carry it over a target and put it down there. The fingers close
//! until both touch the box and then squeeze slightly, so the box is held by
//! friction alone: an approach off to one side lands a finger on the box or
//! closes beside it and the lift comes up empty, and a grasp near the top of
//! the box can slip. Walls at both ends keep the box on the table.
//!
//! Actions: `[vx, vy, grip]`, velocities up to 1 cm per step, `grip > 0`
//! closes. Observation keys: `gripper` (x, y, opening), `object` (x, y, sin,
//! cos of its angle), `object_vel` (vx, vy), `target` (x). Success: the box
//! rests on the table within 4 cm of the target and the gripper is open.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rapier2d::prelude::*;

use gsr_env::{Camera, Env, Observation, Policy, Skill, StepLabel, StepResult};

const HALF_BOX: f32 = 0.03;
const FINGER_HALF: [f32; 2] = [0.008, 0.035];
const OPEN_GAP: f32 = 0.10;
const MAX_MOVE: f32 = 0.01;
const GAP_RATE: f32 = 0.004;
/// Extra closing after both fingers touch: the squeeze that makes friction.
const SQUEEZE: f32 = 0.006;
const WALL_X: f32 = 0.6;
const TARGET_TOL: f32 = 0.04;
/// Side of the square window the eye-in-hand camera sees (metres), its top
/// a quarter above the gripper: the fingers, the box between them and the
/// table under them.
const EYE_WINDOW: f32 = 0.4;

/// The physics world and the gripper's commanded state.
pub struct PickPlace {
    bodies: RigidBodySet,
    colliders: ColliderSet,
    joints: ImpulseJointSet,
    multibody: MultibodyJointSet,
    soft: SoftBodySet,
    pipeline: PhysicsPipeline,
    broad: BroadPhaseBvh,
    narrow: NarrowPhase,
    islands: IslandManager,
    ccd: CCDSolver,
    params: IntegrationParameters,
    object: RigidBodyHandle,
    object_collider: ColliderHandle,
    fingers: [(RigidBodyHandle, ColliderHandle); 2],
    gripper: [f32; 2],
    gap: f32,
    /// Opening at which both fingers first touched the box during this close.
    contact_gap: Option<f32>,
    target: f32,
}

impl Default for PickPlace {
    fn default() -> Self {
        Self::new()
    }
}

impl PickPlace {
    /// A scene with the box at the centre (call [`Env::reset`] to randomise).
    pub fn new() -> Self {
        let mut bodies = RigidBodySet::new();
        let mut colliders = ColliderSet::new();
        let table = bodies.insert(RigidBodyBuilder::fixed().translation(Vector::new(0.0, -0.05)));
        colliders.insert_with_parent(
            ColliderBuilder::cuboid(1.0, 0.05).friction(0.8),
            table,
            &mut bodies,
        );
        for x in [-WALL_X, WALL_X] {
            let wall = bodies.insert(RigidBodyBuilder::fixed().translation(Vector::new(x, 0.5)));
            colliders.insert_with_parent(ColliderBuilder::cuboid(0.02, 0.5), wall, &mut bodies);
        }
        let object = bodies.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(0.0, HALF_BOX))
                .ccd_enabled(true)
                .can_sleep(false),
        );
        let object_collider = colliders.insert_with_parent(
            ColliderBuilder::cuboid(HALF_BOX, HALF_BOX)
                .friction(1.0)
                .density(100.0),
            object,
            &mut bodies,
        );
        let mut finger = || {
            let b = bodies.insert(
                RigidBodyBuilder::kinematic_position_based().translation(Vector::new(0.0, 0.3)),
            );
            let c = colliders.insert_with_parent(
                ColliderBuilder::cuboid(FINGER_HALF[0], FINGER_HALF[1]).friction(1.2),
                b,
                &mut bodies,
            );
            (b, c)
        };
        let fingers = [finger(), finger()];
        let mut env = Self {
            bodies,
            colliders,
            joints: ImpulseJointSet::new(),
            multibody: MultibodyJointSet::new(),
            soft: SoftBodySet::new(),
            pipeline: PhysicsPipeline::new(),
            broad: BroadPhaseBvh::new(),
            narrow: NarrowPhase::new(),
            islands: IslandManager::new(),
            ccd: CCDSolver::new(),
            params: IntegrationParameters::default(),
            object,
            object_collider,
            fingers,
            gripper: [0.0, 0.25],
            gap: OPEN_GAP,
            contact_gap: None,
            target: 0.3,
        };
        env.place_fingers(true);
        env
    }

    fn finger_x(&self, side: usize) -> f32 {
        let offset = self.gap / 2.0 + FINGER_HALF[0];
        if side == 0 {
            self.gripper[0] - offset
        } else {
            self.gripper[0] + offset
        }
    }

    /// Moves the fingers to the commanded pose (teleports them when `reset`).
    fn place_fingers(&mut self, reset: bool) {
        for side in 0..2 {
            let p = Vector::new(self.finger_x(side), self.gripper[1]);
            let body = &mut self.bodies[self.fingers[side].0];
            if reset {
                body.set_translation(p, true);
            } else {
                body.set_next_kinematic_translation(p);
            }
        }
    }

    /// Whether finger `side` is in contact with the box: touching or
    /// penetrating it, by the contact manifold, or by the geometry of the box's
    /// horizontal extent against the finger's inner face (the force sensor a
    /// real gripper stops on).
    fn touching(&self, side: usize) -> bool {
        if self
            .narrow
            .contact_pair(self.fingers[side].1, self.object_collider)
            .is_some_and(|pair| pair.has_any_active_contact())
        {
            return true;
        }
        let (p, angle, _) = self.object_state();
        let half_w = HALF_BOX * (angle.cos().abs() + angle.sin().abs());
        let overlap_y = (p[1] - self.gripper[1]).abs() < half_w + FINGER_HALF[1];
        let inner = self.finger_x(side)
            + if side == 0 {
                FINGER_HALF[0]
            } else {
                -FINGER_HALF[0]
            };
        let reach = if side == 0 {
            inner - (p[0] - half_w)
        } else {
            (p[0] + half_w) - inner
        };
        let between = (p[0] - self.gripper[0]).abs() < self.gap / 2.0 + FINGER_HALF[0];
        overlap_y && between && reach >= -1e-4
    }

    /// The arm's force limit: a finger coming down onto the top of the box
    /// stops there instead of crushing the box into the table.
    fn stop_on_box(&self, wanted_y: f32) -> f32 {
        let (p, angle, _) = self.object_state();
        let half_w = HALF_BOX * (angle.cos().abs() + angle.sin().abs());
        let top = p[1] + half_w;
        let mut y = wanted_y;
        for side in 0..2 {
            let x = self.finger_x(side);
            let over = (x - p[0]).abs() < half_w + FINGER_HALF[0];
            let bottom_now = self.gripper[1] - FINGER_HALF[1];
            // Above the box's centre, the finger is on top of it, not beside it.
            if over && bottom_now >= p[1] {
                y = y.max(top + FINGER_HALF[1]);
            }
        }
        // A finger dragging the box into the table (by friction on its side)
        // meets the same limit: no further descent while the box is pressed in.
        let lowest = p[1] - half_w;
        if lowest < -0.001 && (self.touching(0) || self.touching(1)) {
            y = y.max(self.gripper[1]);
        }
        y
    }

    fn object_state(&self) -> ([f32; 2], f32, [f32; 2]) {
        let body = &self.bodies[self.object];
        let t = body.translation();
        let v = body.linvel();
        ([t.x, t.y], body.rotation().angle(), [v.x, v.y])
    }

    fn observation(&self) -> Observation {
        let (p, angle, v) = self.object_state();
        Observation {
            images: Vec::new(),
            keys: vec![
                ("gripper", vec![self.gripper[0], self.gripper[1], self.gap]),
                ("object", vec![p[0], p[1], angle.sin(), angle.cos()]),
                ("object_vel", vec![v[0], v[1]]),
                ("target", vec![self.target]),
            ],
        }
    }

    fn solved(&self) -> bool {
        let (p, _, v) = self.object_state();
        (p[0] - self.target).abs() < TARGET_TOL
            && p[1] < HALF_BOX * 1.5
            && v[0].hypot(v[1]) < 0.05
            && self.gap > 0.8 * OPEN_GAP
    }
}

impl Env for PickPlace {
    fn reset(&mut self, seed: u64) -> Observation {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let x = rng.random_range(-0.4..-0.1);
        self.target = rng.random_range(0.15..0.45);
        let body = &mut self.bodies[self.object];
        body.set_translation(Vector::new(x, HALF_BOX), true);
        body.set_rotation(Rotation::new(0.0), true);
        body.set_linvel(Vector::ZERO, true);
        body.set_angvel(0.0, true);
        self.gripper = [rng.random_range(-0.2..0.2), rng.random_range(0.2..0.3)];
        self.gap = OPEN_GAP;
        self.contact_gap = None;
        self.place_fingers(true);
        // Fresh contact state, so an episode depends on its seed only.
        self.narrow = NarrowPhase::new();
        self.broad = BroadPhaseBvh::new();
        self.islands = IslandManager::new();
        self.observation()
    }

    fn step(&mut self, action: &[f32]) -> StepResult {
        let a = |i: usize| action.get(i).copied().unwrap_or(0.0).clamp(-1.0, 1.0);
        self.gripper[0] = (self.gripper[0] + MAX_MOVE * a(0)).clamp(-WALL_X + 0.08, WALL_X - 0.08);
        let wanted_y = (self.gripper[1] + MAX_MOVE * a(1)).clamp(FINGER_HALF[1] + 0.002, 0.5);
        self.gripper[1] = self.stop_on_box(wanted_y);
        if a(2) > 0.0 {
            if self.contact_gap.is_none() && self.touching(0) && self.touching(1) {
                self.contact_gap = Some(self.gap);
            }
            let floor = self.contact_gap.map_or(0.0, |g| (g - SQUEEZE).max(0.0));
            self.gap = (self.gap - GAP_RATE).max(floor);
        } else {
            self.contact_gap = None;
            self.gap = (self.gap + GAP_RATE).min(OPEN_GAP);
        }
        self.place_fingers(false);
        self.pipeline.step(
            Vector::new(0.0, -9.81),
            &self.params,
            &mut self.islands,
            &mut self.broad,
            &mut self.narrow,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.joints,
            &mut self.multibody,
            &mut self.soft,
            &mut self.ccd,
            &(),
            &(),
        );
        StepResult {
            success: self.solved(),
            obs: self.observation(),
        }
    }

    fn action_dim(&self) -> usize {
        3
    }

    fn horizon(&self) -> usize {
        1000
    }

    fn render(&self, camera: Camera, size: usize) -> Vec<u8> {
        // The window of the scene the camera sees: left and top edges, width
        // and height in metres.
        let (left, top, width, height) = match camera {
            Camera::Agentview => (-WALL_X, 0.55, 2.0 * WALL_X, 0.6),
            Camera::EyeInHand => (
                self.gripper[0] - EYE_WINDOW / 2.0,
                self.gripper[1] + EYE_WINDOW / 4.0,
                EYE_WINDOW,
                EYE_WINDOW,
            ),
        };
        let mut img = vec![235u8; size * size * 3];
        let to_px = |x: f32, y: f32| {
            let px = ((x - left) / width * size as f32).floor() as i64;
            let py = ((top - y) / height * size as f32).floor() as i64;
            (px, py)
        };
        let mut fill = |x0: f32, y0: f32, x1: f32, y1: f32, rgb: [u8; 3]| {
            let (a, b) = (to_px(x0, y1), to_px(x1, y0));
            for py in a.1.max(0)..=b.1.min(size as i64 - 1) {
                for px in a.0.max(0)..=b.0.min(size as i64 - 1) {
                    let i = (py as usize * size + px as usize) * 3;
                    img[i..i + 3].copy_from_slice(&rgb);
                }
            }
        };
        fill(-WALL_X, -0.05, WALL_X, 0.0, [90, 70, 50]);
        fill(
            self.target - TARGET_TOL,
            -0.01,
            self.target + TARGET_TOL,
            0.0,
            [60, 200, 80],
        );
        let (p, _, _) = self.object_state();
        fill(
            p[0] - HALF_BOX,
            p[1] - HALF_BOX,
            p[0] + HALF_BOX,
            p[1] + HALF_BOX,
            [220, 60, 40],
        );
        for side in 0..2 {
            let x = self.finger_x(side);
            fill(
                x - FINGER_HALF[0],
                self.gripper[1] - FINGER_HALF[1],
                x + FINGER_HALF[0],
                self.gripper[1] + FINGER_HALF[1],
                [50, 50, 60],
            );
        }
        img
    }
}

/// Phases of the scripted pick and place.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Approach,
    Descend,
    Close,
    Lift,
    Carry,
    Lower,
    Release,
    Retreat,
}

/// A scripted pick-and-place operator. It aims above the box, descends,
/// closes, lifts and checks that the box came along; a failed grasp (the box
/// stayed on the table or slipped out) makes it open, rise and try again.
/// `Better` aims within millimetres at full speed; `Okay` is slower with small
/// aiming error and noise; `Worse` is slow and noisy, pauses, and its first
/// attempts aim centimetres off or grasp near the top of the box.
#[derive(Debug, Clone)]
pub struct PickPlaceOperator {
    skill: Skill,
    rng: ChaCha8Rng,
    phase: Phase,
    aim: f32,
    grasp_y: f32,
    timer: usize,
    last_y: f32,
    attempts: usize,
    pause: usize,
    /// Failed grasps so far in this episode (for tests and reports).
    pub failed_grasps: usize,
    /// What each step of the episode was ([`Policy::step_labels`]).
    labels: Vec<StepLabel>,
    /// Where in `labels` the current attempt began.
    attempt_start: usize,
}

const CLEAR_Y: f32 = 0.2;

impl PickPlaceOperator {
    /// An operator of `skill`.
    pub fn new(skill: Skill) -> Self {
        Self {
            skill,
            rng: ChaCha8Rng::seed_from_u64(0),
            phase: Phase::Approach,
            aim: 0.0,
            grasp_y: 0.0,
            timer: 0,
            last_y: 0.0,
            attempts: 0,
            pause: 0,
            failed_grasps: 0,
            labels: Vec::new(),
            attempt_start: 0,
        }
    }

    /// Marks the steps of the attempt now abandoned as a failed attempt
    /// (its pauses stay pauses); the next step begins a new one.
    fn abandon_attempt(&mut self) {
        for label in &mut self.labels[self.attempt_start..] {
            if *label == StepLabel::Progress {
                *label = StepLabel::FailedAttempt;
            }
        }
        self.attempt_start = self.labels.len();
    }

    /// Draws where the next attempt aims (offset from the box centre) and how high it grasps.
    fn plan_attempt(&mut self) {
        let normal =
            |s: f32, rng: &mut ChaCha8Rng| Normal::new(0.0f32, s).expect("valid").sample(rng);
        let good_y = FINGER_HALF[1] + 0.004;
        (self.aim, self.grasp_y) = match self.skill {
            Skill::Better => (normal(0.002, &mut self.rng), good_y),
            Skill::Okay => (
                normal(0.004, &mut self.rng),
                good_y + self.rng.random_range(0.0..0.004),
            ),
            Skill::Worse if self.attempts < 2 && self.rng.random::<f32>() < 0.75 => {
                if self.rng.random::<bool>() {
                    let side = if self.rng.random::<bool>() { 1.0 } else { -1.0 };
                    (side * self.rng.random_range(0.035..0.05), good_y)
                } else {
                    (normal(0.004, &mut self.rng), good_y + 0.045)
                }
            }
            Skill::Worse => (
                normal(0.008, &mut self.rng),
                good_y + self.rng.random_range(0.0..0.01),
            ),
        };
        self.attempts += 1;
    }

    /// Counts a failed grasp and starts a new attempt from above the box.
    fn retry_after_failed_grasp(&mut self) {
        self.failed_grasps += 1;
        self.abandon_attempt();
        self.phase = Phase::Approach;
        self.plan_attempt();
    }

    fn speed(&self) -> f32 {
        match self.skill {
            Skill::Better => 1.0,
            Skill::Okay => 0.6,
            Skill::Worse => 0.4,
        }
    }
}

/// Proportional move towards `target`, capped at `speed`.
fn toward(from: f32, target: f32, speed: f32) -> f32 {
    ((target - from) / MAX_MOVE).clamp(-speed, speed)
}

impl Policy for PickPlaceOperator {
    fn reset(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7069_636b_6f70);
        self.phase = Phase::Approach;
        self.timer = 0;
        self.attempts = 0;
        self.pause = 0;
        self.failed_grasps = 0;
        self.labels.clear();
        self.attempt_start = 0;
        self.plan_attempt();
    }

    fn step_labels(&self) -> Option<Vec<StepLabel>> {
        Some(self.labels.clone())
    }

    fn act(&mut self, obs: &Observation) -> Vec<f32> {
        let g = obs.get("gripper");
        let o = obs.get("object");
        let target = obs.get("target")[0];
        let (gx, gy, gap) = (g[0], g[1], g[2]);
        let (ox, oy) = (o[0], o[1]);
        let speed = self.speed();
        let (noise, pause_prob) = match self.skill {
            Skill::Better => (0.02, 0.0),
            Skill::Okay => (0.08, 0.005),
            Skill::Worse => (0.15, 0.02),
        };
        if self.pause > 0 {
            self.pause -= 1;
            let hold = if matches!(
                self.phase,
                Phase::Close | Phase::Lift | Phase::Carry | Phase::Lower
            ) {
                1.0
            } else {
                -1.0
            };
            self.labels.push(StepLabel::Pause);
            return vec![0.0, 0.0, hold];
        }
        if self.rng.random::<f32>() < pause_prob {
            self.pause = self.rng.random_range(4..20);
        }
        let close = 1.0;
        let open = -1.0;
        let near = |a: f32, b: f32, tol: f32| (a - b).abs() < tol;
        let mut act = match self.phase {
            Phase::Approach => {
                let aim = ox + self.aim;
                if near(gx, aim, 0.002) && near(gy, CLEAR_Y, 0.01) && gap > 0.95 * OPEN_GAP {
                    self.phase = Phase::Descend;
                    self.timer = 0;
                    self.last_y = gy;
                }
                [toward(gx, aim, speed), toward(gy, CLEAR_Y, speed), open]
            }
            Phase::Descend => {
                // A finger resting on the box stops the descent: notice it and re-aim.
                self.timer = if gy < self.last_y - 1e-4 {
                    0
                } else {
                    self.timer + 1
                };
                self.last_y = gy;
                if near(gy, self.grasp_y, 0.002) {
                    self.phase = Phase::Close;
                    self.timer = 0;
                } else if self.timer > 8 {
                    self.retry_after_failed_grasp();
                }
                [
                    toward(gx, ox + self.aim, 0.3 * speed),
                    toward(gy, self.grasp_y, speed),
                    open,
                ]
            }
            Phase::Close => {
                self.timer += 1;
                if self.timer > 25 {
                    self.phase = Phase::Lift;
                }
                [0.0, 0.0, close]
            }
            Phase::Lift => {
                if near(gy, CLEAR_Y, 0.01) {
                    if oy > 0.5 * CLEAR_Y {
                        self.phase = Phase::Carry;
                    } else {
                        // The box did not come along: open, and try again.
                        self.retry_after_failed_grasp();
                    }
                }
                [0.0, toward(gy, CLEAR_Y, 0.7 * speed), close]
            }
            Phase::Carry => {
                if oy < 0.5 * CLEAR_Y {
                    // Slipped out on the way.
                    self.retry_after_failed_grasp();
                }
                if near(gx, target, 0.003) {
                    self.phase = Phase::Lower;
                }
                [
                    toward(gx, target, 0.8 * speed),
                    toward(gy, CLEAR_Y, speed),
                    close,
                ]
            }
            Phase::Lower => {
                if oy < HALF_BOX + 0.004 {
                    self.phase = Phase::Release;
                    self.timer = 0;
                }
                [
                    toward(gx, target, 0.3 * speed),
                    toward(gy, HALF_BOX + 0.012, 0.5 * speed),
                    close,
                ]
            }
            Phase::Release => {
                self.timer += 1;
                if self.timer > 15 {
                    self.phase = Phase::Retreat;
                }
                [0.0, 0.0, open]
            }
            Phase::Retreat => {
                if (ox - target).abs() > TARGET_TOL && oy < 0.05 {
                    // Put down off target: pick it up again.
                    self.abandon_attempt();
                    self.phase = Phase::Approach;
                    self.plan_attempt();
                }
                [0.0, toward(gy, CLEAR_Y, speed), open]
            }
        };
        self.labels.push(StepLabel::Progress);
        let n = Normal::new(0.0f32, noise).expect("valid");
        act[0] += n.sample(&mut self.rng);
        act[1] += n.sample(&mut self.rng);
        act.to_vec()
    }
}
