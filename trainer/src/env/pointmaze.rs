//! OGBench's point maze, reproduced: the same maze maps and coordinates
//! (cell (i, j) has its center at x = 4j - 4, y = 4i - 4; walls are 4 x 4
//! blocks), a point of radius 0.7 that moves by 0.2 * action per step and is
//! stopped by walls, the five evaluation tasks with +-1 uniform noise on
//! start and goal, success within distance 1.0, 1000 steps per episode.
//! Observations and goals are the point's (x, y).

use rand::RngExt;
use std::collections::VecDeque;

/// Maze names this module knows.
pub const MAZE_NAMES: [&str; 2] = ["pointmaze-medium", "pointmaze-large"];

const MAZE_UNIT: f64 = 4.0;
const OFFSET: f64 = 4.0;
/// Half-width of the uniform noise added to task starts and goals.
const TASK_NOISE: f64 = 1.0;
/// Radius of the point's sphere in OGBench's model.
const RADIUS: f64 = 0.7;
/// Success distance for the point agent.
pub const GOAL_TOL: f64 = 1.0;
/// Evaluation step limit.
pub const MAX_STEPS: usize = 1000;
/// How far one step moves the point per unit action.
const STEP_SCALE: f64 = 0.2;

const MEDIUM: [&str; 8] = [
    "########", "#..##..#", "#..#...#", "##...###", "#..#...#", "#.#..#.#", "#...#..#", "########",
];

const LARGE: [&str; 9] = [
    "############",
    "#....#.....#",
    "#.##.#.#.#.#",
    "#......#...#",
    "#.####.###.#",
    "#..#.#.....#",
    "##.#.#.#.###",
    "#..#...#...#",
    "############",
];

type Cell = (usize, usize);

const MEDIUM_TASKS: [(Cell, Cell); 5] = [
    ((1, 1), (6, 6)),
    ((6, 1), (1, 6)),
    ((5, 3), (4, 2)),
    ((6, 5), (6, 1)),
    ((2, 6), (1, 1)),
];
const LARGE_TASKS: [(Cell, Cell); 5] = [
    ((1, 1), (7, 10)),
    ((5, 4), (7, 1)),
    ((7, 4), (1, 10)),
    ((3, 8), (5, 4)),
    ((1, 1), (5, 4)),
];

/// A point-maze environment.
#[derive(Debug, Clone)]
pub struct PointMaze {
    name: &'static str,
    walls: Vec<Vec<bool>>,
    tasks: &'static [(Cell, Cell); 5],
    xy: [f64; 2],
    goal: [f64; 2],
}

/// One step's outcome.
#[derive(Debug, Clone, Copy)]
pub struct MazeStep {
    /// New observation (x, y).
    pub obs: [f64; 2],
    /// Whether the point is within [`GOAL_TOL`] of the goal after the step.
    pub success: bool,
}

impl PointMaze {
    /// The maze called `name` (see [`MAZE_NAMES`]).
    pub fn new(name: &str) -> Option<Self> {
        let (name, map, tasks): (&'static str, &[&str], _) = match name {
            "pointmaze-medium" => ("pointmaze-medium", &MEDIUM, &MEDIUM_TASKS),
            "pointmaze-large" => ("pointmaze-large", &LARGE, &LARGE_TASKS),
            _ => return None,
        };
        let walls = map
            .iter()
            .map(|row| row.bytes().map(|c| c == b'#').collect())
            .collect();
        Some(Self {
            name,
            walls,
            tasks,
            xy: [0.0; 2],
            goal: [0.0; 2],
        })
    }

    /// The environment's name.
    pub fn name(&self) -> &'static str {
        self.name
    }

    /// Observation dimension (x, y).
    pub const fn obs_dim(&self) -> usize {
        2
    }

    /// Action dimension.
    pub const fn action_dim(&self) -> usize {
        2
    }

    /// Whether cell (i, j) is a wall (outside the map counts as wall).
    pub fn is_wall(&self, (i, j): Cell) -> bool {
        self.walls
            .get(i)
            .and_then(|r| r.get(j))
            .copied()
            .unwrap_or(true)
    }

    /// Every free cell, row by row.
    pub fn free_cells(&self) -> Vec<Cell> {
        let mut v = Vec::new();
        for i in 0..self.walls.len() {
            for j in 0..self.walls[i].len() {
                if !self.walls[i][j] {
                    v.push((i, j));
                }
            }
        }
        v
    }

    /// Free cells that are not straight corridors (walls on both sides of a
    /// through passage): OGBench's goal cells for navigate datasets.
    pub fn goal_cells(&self) -> Vec<Cell> {
        self.free_cells()
            .into_iter()
            .filter(|&(i, j)| {
                let f = |c| !self.is_wall(c);
                let vertical = f((i - 1, j)) && f((i + 1, j)) && !f((i, j - 1)) && !f((i, j + 1));
                let horizontal = f((i, j - 1)) && f((i, j + 1)) && !f((i - 1, j)) && !f((i + 1, j));
                !(vertical || horizontal)
            })
            .collect()
    }

    /// Center of cell (i, j).
    pub fn cell_xy(&self, (i, j): Cell) -> [f64; 2] {
        [j as f64 * MAZE_UNIT - OFFSET, i as f64 * MAZE_UNIT - OFFSET]
    }

    /// Cell containing (x, y).
    pub fn xy_cell(&self, xy: [f64; 2]) -> Cell {
        let i = ((xy[1] + OFFSET + 0.5 * MAZE_UNIT) / MAZE_UNIT)
            .floor()
            .max(0.0) as usize;
        let j = ((xy[0] + OFFSET + 0.5 * MAZE_UNIT) / MAZE_UNIT)
            .floor()
            .max(0.0) as usize;
        (i, j)
    }

    /// Adds OGBench's task noise: uniform in [-1, 1] per coordinate.
    pub fn jitter(&self, xy: [f64; 2], rng: &mut impl rand::Rng) -> [f64; 2] {
        let n = TASK_NOISE * MAZE_UNIT / 4.0;
        [
            xy[0] + rng.random_range(-n..=n),
            xy[1] + rng.random_range(-n..=n),
        ]
    }

    /// Starts evaluation task `task` (1..=5): returns (observation, goal).
    pub fn reset_task(&mut self, task: usize, rng: &mut impl rand::Rng) -> ([f64; 2], [f64; 2]) {
        let (start, goal) = self.tasks[task - 1];
        let s = self.jitter(self.cell_xy(start), rng);
        let g = self.jitter(self.cell_xy(goal), rng);
        self.reset_to(s, g);
        (self.xy, self.goal)
    }

    /// Places the point at `xy` with goal `goal`.
    pub fn reset_to(&mut self, xy: [f64; 2], goal: [f64; 2]) {
        self.xy = xy;
        self.goal = goal;
    }

    /// Current position.
    pub fn xy(&self) -> [f64; 2] {
        self.xy
    }

    /// Current goal.
    pub fn goal(&self) -> [f64; 2] {
        self.goal
    }

    /// Moves the point by 0.2 * clip(action) and lets the walls stop it.
    pub fn step(&mut self, action: [f64; 2]) -> MazeStep {
        let a = action.map(|v| {
            if v.is_finite() {
                v.clamp(-1.0, 1.0)
            } else {
                0.0
            }
        });
        let mut p = [
            self.xy[0] + STEP_SCALE * a[0],
            self.xy[1] + STEP_SCALE * a[1],
        ];
        // A step (at most 0.28) is shorter than the radius, so the center never
        // enters a wall and pushing out of each nearby block suffices. Two
        // passes settle corners where two blocks touch the sphere.
        for _ in 0..2 {
            let (ci, cj) = self.xy_cell(p);
            for i in ci.saturating_sub(1)..=ci + 1 {
                for j in cj.saturating_sub(1)..=cj + 1 {
                    if self.is_wall((i, j)) {
                        push_out(&mut p, self.cell_xy((i, j)));
                    }
                }
            }
        }
        self.xy = p;
        MazeStep {
            obs: p,
            success: self.distance_to_goal() <= GOAL_TOL,
        }
    }

    /// Euclidean distance from the point to the goal.
    pub fn distance_to_goal(&self) -> f64 {
        ((self.xy[0] - self.goal[0]).powi(2) + (self.xy[1] - self.goal[1]).powi(2)).sqrt()
    }

    /// OGBench's oracle: the center of the neighbouring cell one BFS step
    /// closer to the goal's cell (the current cell if the goal is unreachable).
    pub fn oracle_subgoal(&self, xy: [f64; 2], goal: [f64; 2]) -> [f64; 2] {
        let start = self.xy_cell(xy);
        let target = self.xy_cell(goal);
        let (h, w) = (self.walls.len(), self.walls[0].len());
        let mut dist = vec![vec![usize::MAX; w]; h];
        dist[target.0][target.1] = 0;
        let mut queue = VecDeque::from([target]);
        while let Some((i, j)) = queue.pop_front() {
            for (ni, nj) in neighbours((i, j)) {
                if !self.is_wall((ni, nj)) && dist[ni][nj] == usize::MAX {
                    dist[ni][nj] = dist[i][j] + 1;
                    queue.push_back((ni, nj));
                }
            }
        }
        let mut best = start;
        for c in neighbours(start) {
            if !self.is_wall(c) && dist[c.0][c.1] < dist[best.0][best.1] {
                best = c;
            }
        }
        self.cell_xy(best)
    }
}

fn neighbours((i, j): Cell) -> impl Iterator<Item = Cell> {
    [
        (i.wrapping_sub(1), j),
        (i, j.wrapping_sub(1)),
        (i + 1, j),
        (i, j + 1),
    ]
    .into_iter()
}

/// Pushes a sphere centered at `p` out of the 4 x 4 block centered at `c`.
fn push_out(p: &mut [f64; 2], c: [f64; 2]) {
    let half = MAZE_UNIT / 2.0;
    let closest = [
        p[0].clamp(c[0] - half, c[0] + half),
        p[1].clamp(c[1] - half, c[1] + half),
    ];
    let d = [p[0] - closest[0], p[1] - closest[1]];
    let dist = (d[0] * d[0] + d[1] * d[1]).sqrt();
    if dist < RADIUS && dist > 0.0 {
        let k = (RADIUS - dist) / dist;
        p[0] += d[0] * k;
        p[1] += d[1] * k;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn layout_matches_ogbench() {
        let m = PointMaze::new("pointmaze-medium").unwrap();
        assert_eq!(m.free_cells().len(), 26);
        assert_eq!(m.cell_xy((1, 1)), [0.0, 0.0]);
        assert_eq!(m.cell_xy((6, 6)), [20.0, 20.0]);
        assert_eq!(m.xy_cell([19.0, 21.5]), (6, 6));
        assert!(m.is_wall((1, 3)) && !m.is_wall((1, 2)));
        let l = PointMaze::new("pointmaze-large").unwrap();
        assert_eq!(l.cell_xy((7, 10)), [36.0, 24.0]);
        assert!(PointMaze::new("antmaze-medium").is_none());
    }

    #[test]
    fn walls_stop_the_point() {
        let mut m = PointMaze::new("pointmaze-medium").unwrap();
        // Cell (1, 2) is free, (1, 3) is a wall whose left face is at x = 6.
        m.reset_to([4.0, 0.0], [100.0, 100.0]);
        for _ in 0..50 {
            m.step([1.0, 0.0]);
        }
        assert!((m.xy()[0] - (6.0 - RADIUS)).abs() < 1e-9, "{:?}", m.xy());
        assert_eq!(m.xy()[1], 0.0);
        // Free motion is exactly 0.2 * action, clipped to [-1, 1].
        m.reset_to([0.0, 0.0], [100.0, 100.0]);
        let s = m.step([0.5, 3.0]);
        assert_eq!(s.obs, [0.1, 0.2]);
    }

    #[test]
    fn oracle_reaches_every_task_goal() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(0);
        for name in MAZE_NAMES {
            let mut m = PointMaze::new(name).unwrap();
            for task in 1..=5 {
                let (_, goal) = m.reset_task(task, &mut rng);
                let mut success = false;
                for _ in 0..MAX_STEPS {
                    let sub = m.oracle_subgoal(m.xy(), goal);
                    let d = [sub[0] - m.xy()[0], sub[1] - m.xy()[1]];
                    let n = (d[0] * d[0] + d[1] * d[1]).sqrt() + 1e-6;
                    // Near the goal's cell the oracle returns that cell's center; head for the goal.
                    let a = if m.xy_cell(m.xy()) == m.xy_cell(goal) {
                        [goal[0] - m.xy()[0], goal[1] - m.xy()[1]]
                    } else {
                        [d[0] / n, d[1] / n]
                    };
                    if m.step(a).success {
                        success = true;
                        break;
                    }
                }
                assert!(success, "{name} task {task}");
            }
        }
    }
}
