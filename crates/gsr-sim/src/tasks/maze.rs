//! A point in a 2-D maze with two routes of equal length and dead ends: the
//! case where GSR stitches the good parts of different demos together.
//!
//! The maze is a 9 x 9 grid of unit cells; the point (radius 0.2) moves by up
//! to 0.12 cells per step in each axis and cannot enter wall cells. Success is
//! reaching within 0.35 of the goal cell's centre.

use std::collections::VecDeque;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use gsr_env::{Camera, Env, Observation, Policy, Skill, StepLabel, StepResult};

const LAYOUT: [&str; 9] = [
    "#########",
    "#...#..G#",
    "#.#.#.#.#",
    "#.#...#.#",
    "#.#####.#",
    "#.....#.#",
    "#.###.#.#",
    "#S..#...#",
    "#########",
];
const SIZE: usize = 9;
const RADIUS: f32 = 0.2;
/// Side of the square window (cells) the eye-in-hand camera sees, centred
/// on the point: the cells around it.
const EYE_WINDOW: f32 = 3.0;
const MAX_STEP: f32 = 0.12;
const GOAL_RADIUS: f32 = 0.35;
/// Cells (row, col) that end nowhere, for the worse operator's detours.
const DEAD_ENDS: [(usize, usize); 3] = [(7, 3), (2, 1), (3, 5)];
/// One cell on each route, to make an operator take that route.
const ROUTE_VIA: [(usize, usize); 2] = [(1, 1), (5, 5)];

fn find(c: u8) -> (usize, usize) {
    for (r, row) in LAYOUT.iter().enumerate() {
        if let Some(col) = row.bytes().position(|b| b == c) {
            return (r, col);
        }
    }
    unreachable!("layout has the marker")
}

fn wall(r: i64, c: i64) -> bool {
    r < 0
        || c < 0
        || r >= SIZE as i64
        || c >= SIZE as i64
        || LAYOUT[r as usize].as_bytes()[c as usize] == b'#'
}

/// Whether a disc of `RADIUS` at `(x, y)` (x = column, y = row, in cells) overlaps a wall.
fn blocked(x: f32, y: f32) -> bool {
    let (c0, c1) = ((x - RADIUS).floor() as i64, (x + RADIUS).floor() as i64);
    let (r0, r1) = ((y - RADIUS).floor() as i64, (y + RADIUS).floor() as i64);
    for r in r0..=r1 {
        for c in c0..=c1 {
            if wall(r, c) {
                // Closest point of the cell to the disc centre.
                let px = x.clamp(c as f32, c as f32 + 1.0);
                let py = y.clamp(r as f32, r as f32 + 1.0);
                if (px - x).powi(2) + (py - y).powi(2) < RADIUS * RADIUS {
                    return true;
                }
            }
        }
    }
    false
}

/// Shortest cell path from `from` to `to` (both included), by BFS.
fn cell_path(from: (usize, usize), to: (usize, usize)) -> Vec<(usize, usize)> {
    let mut prev = vec![vec![None; SIZE]; SIZE];
    let mut queue = VecDeque::from([from]);
    prev[from.0][from.1] = Some(from);
    while let Some((r, c)) = queue.pop_front() {
        if (r, c) == to {
            break;
        }
        for (dr, dc) in [(-1i64, 0i64), (0, 1), (1, 0), (0, -1)] {
            let (nr, nc) = (r as i64 + dr, c as i64 + dc);
            if !wall(nr, nc) && prev[nr as usize][nc as usize].is_none() {
                prev[nr as usize][nc as usize] = Some((r, c));
                queue.push_back((nr as usize, nc as usize));
            }
        }
    }
    let mut path = vec![to];
    while *path.last().expect("non-empty") != from {
        let (r, c) = *path.last().expect("non-empty");
        path.push(prev[r][c].expect("maze is connected"));
    }
    path.reverse();
    path
}

/// The maze environment. Observation keys: `pos` (x, y in cells / 9) and
/// `vel` (last displacement, in cells per step / 0.12).
#[derive(Debug, Clone)]
pub struct Maze {
    pos: [f32; 2],
    vel: [f32; 2],
}

impl Default for Maze {
    fn default() -> Self {
        Self::new()
    }
}

impl Maze {
    /// A maze with the point at the start cell.
    pub fn new() -> Self {
        let (r, c) = find(b'S');
        Self {
            pos: [c as f32 + 0.5, r as f32 + 0.5],
            vel: [0.0; 2],
        }
    }

    fn observation(&self) -> Observation {
        Observation {
            images: Vec::new(),
            keys: vec![
                (
                    "pos",
                    vec![self.pos[0] / SIZE as f32, self.pos[1] / SIZE as f32],
                ),
                ("vel", vec![self.vel[0] / MAX_STEP, self.vel[1] / MAX_STEP]),
            ],
        }
    }

    fn at_goal(&self) -> bool {
        let (r, c) = find(b'G');
        let (dx, dy) = (
            self.pos[0] - (c as f32 + 0.5),
            self.pos[1] - (r as f32 + 0.5),
        );
        dx * dx + dy * dy < GOAL_RADIUS * GOAL_RADIUS
    }
}

impl Env for Maze {
    fn reset(&mut self, seed: u64) -> Observation {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (r, c) = find(b'S');
        self.pos = [
            c as f32 + 0.5 + rng.random_range(-0.25..0.25),
            r as f32 + 0.5 + rng.random_range(-0.25..0.25),
        ];
        self.vel = [0.0; 2];
        self.observation()
    }

    fn step(&mut self, action: &[f32]) -> StepResult {
        let start = self.pos;
        for axis in 0..2 {
            let mut next = self.pos;
            next[axis] += MAX_STEP * action[axis].clamp(-1.0, 1.0);
            if !blocked(next[0], next[1]) {
                self.pos = next;
            }
        }
        self.vel = [self.pos[0] - start[0], self.pos[1] - start[1]];
        StepResult {
            obs: self.observation(),
            success: self.at_goal(),
        }
    }

    fn action_dim(&self) -> usize {
        2
    }

    fn horizon(&self) -> usize {
        800
    }

    fn render(&self, camera: Camera, size: usize) -> Vec<u8> {
        // The window of the maze the camera sees: left, top and side in cells.
        let (left, top, side) = match camera {
            Camera::Agentview => (0.0, 0.0, SIZE as f32),
            Camera::EyeInHand => (
                self.pos[0] - EYE_WINDOW / 2.0,
                self.pos[1] - EYE_WINDOW / 2.0,
                EYE_WINDOW,
            ),
        };
        let mut img = vec![0u8; size * size * 3];
        let (gr, gc) = find(b'G');
        for py in 0..size {
            for px in 0..size {
                let (x, y) = (
                    left + (px as f32 + 0.5) * side / size as f32,
                    top + (py as f32 + 0.5) * side / size as f32,
                );
                let rgb = if (x - self.pos[0]).powi(2) + (y - self.pos[1]).powi(2) < RADIUS * RADIUS
                {
                    [230, 60, 40]
                } else if wall(y.floor() as i64, x.floor() as i64) {
                    [40, 40, 40]
                } else if (y as usize, x as usize) == (gr, gc) {
                    [60, 200, 80]
                } else {
                    [235, 235, 235]
                };
                img[(py * size + px) * 3..(py * size + px) * 3 + 3].copy_from_slice(&rgb);
            }
        }
        img
    }
}

/// A scripted maze operator: follows a cell path to the goal. `Better` takes
/// the shortest path at full speed; `Okay` picks one of the two routes at
/// random, slower and noisier; `Worse` first wanders into a dead end and
/// backs out, slow, noisy and pausing.
#[derive(Debug, Clone)]
pub struct MazeOperator {
    skill: Skill,
    rng: ChaCha8Rng,
    waypoints: Vec<(usize, usize)>,
    next: usize,
    pause: usize,
    /// The waypoints (indices) of the dead end entered and left, if any.
    detour: std::ops::Range<usize>,
    /// What each step of the episode was ([`Policy::step_labels`]).
    labels: Vec<StepLabel>,
}

impl MazeOperator {
    /// An operator of `skill`.
    pub fn new(skill: Skill) -> Self {
        Self {
            skill,
            rng: ChaCha8Rng::seed_from_u64(0),
            waypoints: Vec::new(),
            next: 0,
            pause: 0,
            detour: 0..0,
            labels: Vec::new(),
        }
    }

    fn plan(&mut self, from: (usize, usize)) {
        let goal = find(b'G');
        let mut stops = Vec::new();
        match self.skill {
            Skill::Better => {}
            Skill::Okay => stops.push(ROUTE_VIA[self.rng.random_range(0..2)]),
            Skill::Worse => {
                stops.push(DEAD_ENDS[self.rng.random_range(0..DEAD_ENDS.len())]);
                stops.push(ROUTE_VIA[self.rng.random_range(0..2)]);
            }
        }
        stops.push(goal);
        let mut at = from;
        self.waypoints = vec![from];
        for &stop in &stops {
            self.waypoints
                .extend(cell_path(at, stop).into_iter().skip(1));
            at = stop;
        }
        self.next = 0;
        // The detour: from the first waypoint off the direct route to the
        // operator's chosen way (its stop after the dead end) until the
        // route is rejoined.
        self.detour = 0..0;
        if self.skill == Skill::Worse {
            let direct = cell_path(from, stops[1]);
            let off = |c: &(usize, usize)| !direct.contains(c);
            if let Some(start) = self.waypoints.iter().position(off) {
                let end = self.waypoints[start..]
                    .iter()
                    .position(|c| !off(c))
                    .map_or(self.waypoints.len(), |k| start + k);
                self.detour = start..end;
            }
        }
    }
}

impl Policy for MazeOperator {
    fn reset(&mut self, seed: u64) {
        // Operator quirks come from the seed, but not the same stream as the env.
        self.rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6d61_7a65_6f70);
        self.waypoints.clear();
        self.pause = 0;
        self.labels.clear();
    }

    fn step_labels(&self) -> Option<Vec<StepLabel>> {
        Some(self.labels.clone())
    }

    fn act(&mut self, obs: &Observation) -> Vec<f32> {
        let p = obs.get("pos");
        let (x, y) = (p[0] * SIZE as f32, p[1] * SIZE as f32);
        if self.waypoints.is_empty() {
            self.plan((y as usize, x as usize));
        }
        let (speed, noise, pause_prob) = match self.skill {
            Skill::Better => (1.0, 0.02, 0.0),
            Skill::Okay => (0.6, 0.15, 0.01),
            Skill::Worse => (0.5, 0.35, 0.03),
        };
        if self.pause > 0 {
            self.pause -= 1;
            self.labels.push(StepLabel::Pause);
            return vec![0.0, 0.0];
        }
        if self.rng.random::<f32>() < pause_prob {
            self.pause = self.rng.random_range(3..15);
        }
        let target = loop {
            let (r, c) = self.waypoints[self.next];
            let t = (c as f32 + 0.5, r as f32 + 0.5);
            let close = (t.0 - x).abs() < 0.12 && (t.1 - y).abs() < 0.12;
            if close && self.next + 1 < self.waypoints.len() {
                self.next += 1;
            } else {
                break t;
            }
        };
        self.labels.push(if self.detour.contains(&self.next) {
            StepLabel::Detour
        } else {
            StepLabel::Progress
        });
        let n = Normal::new(0.0f32, noise).expect("valid");
        let gain = |d: f32| (d / MAX_STEP).clamp(-1.0, 1.0) * speed;
        vec![
            gain(target.0 - x) + n.sample(&mut self.rng),
            gain(target.1 - y) + n.sample(&mut self.rng),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn walls_block_and_paths_connect() {
        assert!(blocked(0.5, 0.5));
        assert!(!blocked(1.5, 7.5));
        let path = cell_path(find(b'S'), find(b'G'));
        assert_eq!(path.len(), 17, "16 moves either way");
        assert!(path.iter().all(|&(r, c)| !wall(r as i64, c as i64)));
    }
}
