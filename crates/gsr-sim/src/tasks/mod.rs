//! The built-in tasks and their scripted operators.

pub mod maze;
pub mod pick_place;

use gsr_env::{Env, Policy, Skill};

/// The built-in tasks, by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TaskKind {
    /// [`maze::Maze`].
    Maze,
    /// [`pick_place::PickPlace`].
    PickPlace,
}

impl TaskKind {
    /// Every task.
    pub const ALL: [TaskKind; 2] = [TaskKind::Maze, TaskKind::PickPlace];

    /// The task's name on the command line and in datasets.
    pub fn name(self) -> &'static str {
        match self {
            TaskKind::Maze => "maze",
            TaskKind::PickPlace => "pick-place",
        }
    }

    /// Parses [`TaskKind::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }

    /// The observation keys a real robot would know without a camera (the
    /// gripper's own state; the maze point's velocity): what an image
    /// policy sees besides its cameras, which must show the rest.
    pub fn proprio_keys(self) -> &'static [&'static str] {
        match self {
            TaskKind::Maze => &["vel"],
            TaskKind::PickPlace => &["gripper"],
        }
    }
}

/// A task: how to make its environment and its scripted operators.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Task(pub TaskKind);

impl Task {
    /// A fresh environment.
    pub fn env(self) -> Box<dyn Env> {
        match self.0 {
            TaskKind::Maze => Box::new(maze::Maze::new()),
            TaskKind::PickPlace => Box::new(pick_place::PickPlace::new()),
        }
    }

    /// A scripted operator of the given skill.
    pub fn operator(self, skill: Skill) -> Box<dyn Policy> {
        match self.0 {
            TaskKind::Maze => Box::new(maze::MazeOperator::new(skill)),
            TaskKind::PickPlace => Box::new(pick_place::PickPlaceOperator::new(skill)),
        }
    }
}
