//! One design move of the offline scenario: an obstacle steps one cell, or stays.

use serde::{Deserialize, Serialize};

/// One design move. As an integer action: 0 stay, 1 +x, 2 −x, 3 +y, 4 −y.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GridMove {
    Stay,
    Right,
    Left,
    Up,
    Down,
}

impl GridMove {
    pub const ALL: [GridMove; 5] = [GridMove::Stay, GridMove::Right, GridMove::Left, GridMove::Up, GridMove::Down];

    pub fn from_index(i: u32) -> Option<Self> {
        Self::ALL.get(i as usize).copied()
    }

    pub fn index(self) -> u32 {
        Self::ALL.iter().position(|&m| m == self).unwrap() as u32
    }

    pub fn offset(self) -> (i64, i64) {
        match self {
            GridMove::Stay => (0, 0),
            GridMove::Right => (1, 0),
            GridMove::Left => (-1, 0),
            GridMove::Up => (0, 1),
            GridMove::Down => (0, -1),
        }
    }
}
