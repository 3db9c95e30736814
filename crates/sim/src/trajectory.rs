//! Where a mote is over time: static, back-and-forth lines, circles, a drone's lawn-mower
//! passes, and a hand-held random walk.
//!
//! The random walk imitates a hand moving a mote from one place to the next: it heads for a
//! waypoint drawn uniformly in the ball of `radius_m` around the centre at a leg speed of
//! 0.5-1.5 x `speed_m_s`, slows down as it arrives, and picks a new waypoint on arrival or after
//! 0.5-3 s. The velocity follows that target with bounded acceleration (`max_accel_m_s2`),
//! integrated in 10 ms steps with constant acceleration inside a step. Velocity is continuous,
//! acceleration bounded: the kind of motion the paper's hand-held take 5 shows (~0.1-0.5 m/s).

use nalgebra::{Point3, Vector3};
use rand::Rng;
use rand::rngs::SmallRng;
use serde::{Deserialize, Serialize};

/// A trajectory as written in a scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum TrajectoryConfig {
    /// Does not move.
    Static {
        /// Position, metres (world frame).
        position_m: [f64; 3],
    },
    /// Back and forth between two points at constant speed.
    Line {
        /// One end, metres.
        from_m: [f64; 3],
        /// The other end, metres.
        to_m: [f64; 3],
        /// Speed, m/s.
        speed_m_s: f64,
    },
    /// A circle at constant speed.
    Circle {
        /// Centre, metres.
        center_m: [f64; 3],
        /// Radius, metres.
        radius_m: f64,
        /// Time for one turn, seconds.
        period_s: f64,
        /// Normal of the circle's plane (need not be unit length).
        #[serde(default = "default_circle_axis")]
        axis: [f64; 3],
    },
    /// A drone's lawn-mower survey at constant speed: `rows` parallel passes along `row_m`,
    /// `step_m` apart, joined by half-circle turns (diameter = the row spacing, so the
    /// centripetal acceleration is `2 v^2 / |step|`), and a straight leg back to the start along
    /// the first end (quarter turns of the same radius): a closed loop with continuous velocity.
    LawnMower {
        /// Start of the first pass, metres.
        corner_m: [f64; 3],
        /// One pass: its direction and length, metres.
        row_m: [f64; 3],
        /// From one pass to the next, metres (its part along `row_m` is ignored).
        step_m: [f64; 3],
        /// Passes (an even number; an odd one is rounded up).
        rows: u32,
        /// Speed, m/s.
        speed_m_s: f64,
    },
    /// A hand-held random walk around a centre.
    RandomWalk {
        /// Centre of the region the walk stays near, metres.
        center_m: [f64; 3],
        /// Radius beyond which the walk is pulled back, metres.
        radius_m: f64,
        /// Standard deviation of the target velocity per axis, m/s.
        #[serde(default = "default_walk_speed")]
        speed_m_s: f64,
        /// Largest acceleration, m/s^2.
        #[serde(default = "default_walk_accel")]
        max_accel_m_s2: f64,
    },
}

fn default_circle_axis() -> [f64; 3] {
    [0.0, 0.0, 1.0]
}
fn default_walk_speed() -> f64 {
    0.25
}
fn default_walk_accel() -> f64 {
    2.0
}

impl TrajectoryConfig {
    /// The position at t = 0 (the start of a random walk is its centre).
    pub fn start_m(&self) -> [f64; 3] {
        match self {
            TrajectoryConfig::Static { position_m } => *position_m,
            TrajectoryConfig::Line { from_m, .. } => *from_m,
            TrajectoryConfig::Circle { .. } => {
                let p = Trajectory::new(self, Vector3::zeros(), 0).position(0.0);
                [p.x, p.y, p.z]
            }
            TrajectoryConfig::RandomWalk { center_m, .. } => *center_m,
            TrajectoryConfig::LawnMower { corner_m, .. } => *corner_m,
        }
    }

    /// Checks the numbers (finite, positive where they must be).
    pub fn validate(&self) -> Result<(), String> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        match self {
            TrajectoryConfig::Static { position_m } if finite(position_m) => Ok(()),
            TrajectoryConfig::Line {
                from_m,
                to_m,
                speed_m_s,
            } if finite(from_m) && finite(to_m) && speed_m_s.is_finite() && *speed_m_s >= 0.0 => {
                Ok(())
            }
            TrajectoryConfig::Circle {
                center_m,
                radius_m,
                period_s,
                axis,
            } if finite(center_m)
                && finite(axis)
                && Vector3::from(*axis).norm() > 1e-9
                && radius_m.is_finite()
                && *radius_m >= 0.0
                && period_s.is_finite()
                && *period_s > 0.0 =>
            {
                Ok(())
            }
            TrajectoryConfig::RandomWalk {
                center_m,
                radius_m,
                speed_m_s,
                max_accel_m_s2,
            } if finite(center_m)
                && radius_m.is_finite()
                && *radius_m >= 0.0
                && speed_m_s.is_finite()
                && *speed_m_s >= 0.0
                && max_accel_m_s2.is_finite()
                && *max_accel_m_s2 > 0.0 =>
            {
                Ok(())
            }
            TrajectoryConfig::LawnMower {
                corner_m,
                row_m,
                step_m,
                rows,
                speed_m_s,
            } if finite(corner_m)
                && finite(row_m)
                && finite(step_m)
                && Vector3::from(*row_m).norm() > 1e-6
                && lawn_mower_step(row_m, step_m).norm() > 1e-6
                && *rows >= 1
                && *rows <= 10_000
                && speed_m_s.is_finite()
                && *speed_m_s >= 0.0 =>
            {
                Ok(())
            }
            other => Err(format!(
                "trajectory has non-finite or out-of-range numbers: {other:?}"
            )),
        }
    }
}

/// The part of `step` perpendicular to `row`.
fn lawn_mower_step(row: &[f64; 3], step: &[f64; 3]) -> Vector3<f64> {
    let r = Vector3::from(*row);
    let s = Vector3::from(*step);
    let n2 = r.norm_squared();
    if n2 > 0.0 {
        s - r * (s.dot(&r) / n2)
    } else {
        s
    }
}

/// One piece of a planar path (coordinates along the row and along the step, metres).
#[derive(Debug, Clone, Copy)]
enum Piece {
    /// From `start` in unit direction `dir`.
    Line { start: [f64; 2], dir: [f64; 2] },
    /// Around `center` with `radius`, from angle `from` (rad), turning by `sign` (+1 / -1).
    Arc {
        center: [f64; 2],
        radius: f64,
        from: f64,
        sign: f64,
    },
}

/// A closed planar path of pieces with their lengths.
#[derive(Debug, Clone)]
struct PlanarPath {
    pieces: Vec<(Piece, f64)>,
    total: f64,
}

impl PlanarPath {
    /// The lawn-mower loop: `rows` (even) passes of `length`, `spacing` apart.
    fn lawn_mower(length: f64, spacing: f64, rows: u32) -> PlanarPath {
        use core::f64::consts::{FRAC_PI_2, PI};
        let r = spacing / 2.0;
        let rows = rows.max(2).next_multiple_of(2);
        let mut pieces = Vec::new();
        for row in 0..rows {
            let y = f64::from(row) * spacing;
            let forward = row % 2 == 0;
            let (x0, dir) = if forward { (0.0, 1.0) } else { (length, -1.0) };
            pieces.push((
                Piece::Line {
                    start: [x0, y],
                    dir: [dir, 0.0],
                },
                length,
            ));
            if row + 1 < rows {
                // Half turn at the far (forward) or near end, towards +y.
                let (cx, from, sign) = if forward {
                    (length, -FRAC_PI_2, 1.0)
                } else {
                    (0.0, -FRAC_PI_2, -1.0)
                };
                pieces.push((
                    Piece::Arc {
                        center: [cx, y + r],
                        radius: r,
                        from: if forward { from } else { PI - from },
                        sign,
                    },
                    PI * r,
                ));
            }
        }
        // The last pass ends at x = 0 heading -x: quarter turn to -y, back down, quarter turn
        // to +x at the start.
        let top = f64::from(rows - 1) * spacing;
        pieces.push((
            Piece::Arc {
                center: [0.0, top - r],
                radius: r,
                from: FRAC_PI_2,
                sign: 1.0,
            },
            FRAC_PI_2 * r,
        ));
        pieces.push((
            Piece::Line {
                start: [-r, top - r],
                dir: [0.0, -1.0],
            },
            (top - 2.0 * r).max(0.0),
        ));
        pieces.push((
            Piece::Arc {
                center: [0.0, r],
                radius: r,
                from: PI,
                sign: 1.0,
            },
            FRAC_PI_2 * r,
        ));
        let total = pieces.iter().map(|(_, l)| l).sum();
        PlanarPath { pieces, total }
    }

    /// The point at arc length `s` (taken modulo the loop's length).
    fn at(&self, s: f64) -> [f64; 2] {
        let mut s = s.rem_euclid(self.total.max(f64::MIN_POSITIVE));
        for (piece, length) in &self.pieces {
            if s <= *length {
                return match *piece {
                    Piece::Line { start, dir } => [start[0] + dir[0] * s, start[1] + dir[1] * s],
                    Piece::Arc {
                        center,
                        radius,
                        from,
                        sign,
                    } => {
                        let a = from + sign * s / radius;
                        [center[0] + radius * a.cos(), center[1] + radius * a.sin()]
                    }
                };
            }
            s -= length;
        }
        [0.0, 0.0]
    }
}

const WALK_STEP_S: f64 = 0.01;

/// One constant-acceleration step of the random walk.
#[derive(Debug, Clone, Copy)]
struct WalkStep {
    t0: f64,
    p: Vector3<f64>,
    v: Vector3<f64>,
    a: Vector3<f64>,
}

impl WalkStep {
    fn at(&self, t: f64) -> Vector3<f64> {
        let tau = t - self.t0;
        self.p + self.v * tau + self.a * (0.5 * tau * tau)
    }
}

#[derive(Debug, Clone)]
struct Walk {
    center: Vector3<f64>,
    radius: f64,
    speed: f64,
    max_accel: f64,
    target_v: Vector3<f64>,
    waypoint: Vector3<f64>,
    leg_speed: f64,
    next_target_t: f64,
    prev: WalkStep,
    cur: WalkStep,
    rng: SmallRng,
}

impl Walk {
    fn accel_for(&self, v: Vector3<f64>) -> Vector3<f64> {
        // follow the target velocity with a 0.25 s time constant, bounded
        let want = (self.target_v - v) / 0.25;
        let n = want.norm();
        if n > self.max_accel {
            want * (self.max_accel / n)
        } else {
            want
        }
    }

    fn new_waypoint(&mut self, t: f64) {
        // uniform in the ball of `radius` around the centre
        let dir = loop {
            let v = Vector3::new(
                self.rng.random_range(-1.0..1.0),
                self.rng.random_range(-1.0..1.0),
                self.rng.random_range(-1.0..1.0),
            );
            if v.norm_squared() <= 1.0 {
                break v;
            }
        };
        self.waypoint = self.center + dir * self.radius;
        self.leg_speed = self.speed * self.rng.random_range(0.5..1.5);
        self.next_target_t = t + self.rng.random_range(0.5..3.0);
    }

    fn step(&mut self) {
        let t1 = self.cur.t0 + WALK_STEP_S;
        let p1 = self.cur.at(t1);
        let v1 = self.cur.v + self.cur.a * WALK_STEP_S;
        let mut to = self.waypoint - p1;
        if to.norm() < 0.01 || t1 >= self.next_target_t {
            self.new_waypoint(t1);
            to = self.waypoint - p1;
        }
        let d = to.norm();
        // head for the waypoint, slowing down over the last ~0.4 s
        self.target_v = if d > 1e-9 {
            to * (self.leg_speed.min(d / 0.4) / d)
        } else {
            Vector3::zeros()
        };
        let a1 = self.accel_for(v1);
        self.prev = self.cur;
        self.cur = WalkStep {
            t0: t1,
            p: p1,
            v: v1,
            a: a1,
        };
    }

    fn position(&mut self, t: f64) -> Vector3<f64> {
        while t >= self.cur.t0 + WALK_STEP_S {
            self.step();
        }
        if t >= self.cur.t0 {
            self.cur.at(t)
        } else {
            self.prev.at(t)
        }
    }
}

/// A running trajectory. Positions are asked for in (nearly) non-decreasing time: a random walk
/// only steps forward and remembers one step back.
#[derive(Debug, Clone)]
pub struct Trajectory {
    kind: Kind,
    offset: Vector3<f64>,
}

#[derive(Debug, Clone)]
enum Kind {
    Static(Vector3<f64>),
    Line {
        from: Vector3<f64>,
        dir: Vector3<f64>,
        length: f64,
        speed: f64,
    },
    Circle {
        center: Vector3<f64>,
        u: Vector3<f64>,
        v: Vector3<f64>,
        radius: f64,
        omega: f64,
    },
    Walk(Box<Walk>),
    LawnMower {
        corner: Vector3<f64>,
        u: Vector3<f64>,
        w: Vector3<f64>,
        path: PlanarPath,
        speed: f64,
    },
}

impl Trajectory {
    /// A running trajectory for `config`, shifted by `offset` (motes of one group spread out),
    /// with its own random stream `seed` (random walks only).
    pub fn new(config: &TrajectoryConfig, offset: Vector3<f64>, seed: u64) -> Trajectory {
        use rand::SeedableRng;
        let kind = match config {
            TrajectoryConfig::Static { position_m } => Kind::Static(Vector3::from(*position_m)),
            TrajectoryConfig::Line {
                from_m,
                to_m,
                speed_m_s,
            } => {
                let from = Vector3::from(*from_m);
                let d = Vector3::from(*to_m) - from;
                let length = d.norm();
                let dir = if length > 0.0 {
                    d / length
                } else {
                    Vector3::zeros()
                };
                Kind::Line {
                    from,
                    dir,
                    length,
                    speed: *speed_m_s,
                }
            }
            TrajectoryConfig::Circle {
                center_m,
                radius_m,
                period_s,
                axis,
            } => {
                let n = Vector3::from(*axis).normalize();
                let helper = if n.x.abs() < 0.9 {
                    Vector3::x()
                } else {
                    Vector3::y()
                };
                let u = n.cross(&helper).normalize();
                let v = n.cross(&u);
                Kind::Circle {
                    center: Vector3::from(*center_m),
                    u,
                    v,
                    radius: *radius_m,
                    omega: core::f64::consts::TAU / period_s,
                }
            }
            TrajectoryConfig::LawnMower {
                corner_m,
                row_m,
                step_m,
                rows,
                speed_m_s,
            } => {
                let row = Vector3::from(*row_m);
                let step = lawn_mower_step(row_m, step_m);
                Kind::LawnMower {
                    corner: Vector3::from(*corner_m),
                    u: row.normalize(),
                    w: step.normalize(),
                    path: PlanarPath::lawn_mower(row.norm(), step.norm(), *rows),
                    speed: *speed_m_s,
                }
            }
            TrajectoryConfig::RandomWalk {
                center_m,
                radius_m,
                speed_m_s,
                max_accel_m_s2,
            } => {
                let c = Vector3::from(*center_m);
                let start = WalkStep {
                    t0: 0.0,
                    p: c,
                    v: Vector3::zeros(),
                    a: Vector3::zeros(),
                };
                Kind::Walk(Box::new(Walk {
                    center: c,
                    radius: *radius_m,
                    speed: *speed_m_s,
                    max_accel: *max_accel_m_s2,
                    target_v: Vector3::zeros(),
                    waypoint: c,
                    leg_speed: 0.0,
                    next_target_t: 0.0,
                    prev: start,
                    cur: start,
                    rng: SmallRng::seed_from_u64(seed),
                }))
            }
        };
        Trajectory { kind, offset }
    }

    /// The position at simulated time `t_s`, metres (world frame).
    pub fn position(&mut self, t_s: f64) -> Point3<f64> {
        let p = match &mut self.kind {
            Kind::Static(p) => *p,
            Kind::Line {
                from,
                dir,
                length,
                speed,
            } => {
                if *length <= 0.0 {
                    *from
                } else {
                    // ping-pong: distance along the line folds over [0, length]
                    let s = (*speed * t_s.max(0.0)).rem_euclid(2.0 * *length);
                    let s = if s > *length { 2.0 * *length - s } else { s };
                    *from + *dir * s
                }
            }
            Kind::Circle {
                center,
                u,
                v,
                radius,
                omega,
            } => {
                let (s, c) = (*omega * t_s).sin_cos();
                *center + (*u * c + *v * s) * *radius
            }
            Kind::Walk(walk) => walk.position(t_s),
            Kind::LawnMower {
                corner,
                u,
                w,
                path,
                speed,
            } => {
                let [x, y] = path.at(*speed * t_s.max(0.0));
                *corner + *u * x + *w * y
            }
        };
        Point3::from(p + self.offset)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_ping_pongs() {
        let cfg = TrajectoryConfig::Line {
            from_m: [0.0, 0.0, 0.0],
            to_m: [1.0, 0.0, 0.0],
            speed_m_s: 0.5,
        };
        let mut t = Trajectory::new(&cfg, Vector3::zeros(), 0);
        assert!((t.position(1.0).x - 0.5).abs() < 1e-12);
        assert!((t.position(2.0).x - 1.0).abs() < 1e-12);
        assert!((t.position(3.0).x - 0.5).abs() < 1e-12);
        assert!((t.position(4.0).x - 0.0).abs() < 1e-12);
    }

    #[test]
    fn lawn_mower_is_a_closed_loop_at_constant_speed_with_bounded_turns() {
        let cfg = TrajectoryConfig::LawnMower {
            corner_m: [-0.2, 0.4, 0.8],
            row_m: [0.4, 0.0, 0.0],
            step_m: [0.0, 0.0, 0.1],
            rows: 4,
            speed_m_s: 0.5,
        };
        cfg.validate().unwrap();
        let mut t = Trajectory::new(&cfg, Vector3::zeros(), 0);
        let p0 = t.position(0.0);
        assert!((p0 - Point3::new(-0.2, 0.4, 0.8)).norm() < 1e-12);
        // Loop: 4 rows of 0.4 m, 3 half turns of radius 0.05, two quarter turns, and the
        // straight leg back of 0.3 - 0.1 m.
        let r: f64 = 0.05;
        let pi = core::f64::consts::PI;
        let length = 4.0 * 0.4 + 3.0 * pi * r + pi * r + 0.2;
        let period = length / 0.5;
        assert!((t.position(period) - p0).norm() < 1e-9);
        // Speed constant, acceleration at most 2 v^2 / spacing = 5 m/s^2 (finite differences).
        let dt = 1e-3;
        let mut max_accel: f64 = 0.0;
        let mut prev = t.position(0.0);
        let mut prev_v: Option<Vector3<f64>> = None;
        let mut i = 1;
        while f64::from(i) * dt < 2.0 * period {
            let p = t.position(f64::from(i) * dt);
            let v = (p - prev) / dt;
            assert!((v.norm() - 0.5).abs() < 0.01, "speed {} at {i}", v.norm());
            if let Some(pv) = prev_v {
                max_accel = max_accel.max((v - pv).norm() / dt);
            }
            prev_v = Some(v);
            prev = p;
            i += 1;
        }
        assert!(max_accel < 5.3 && max_accel > 4.5, "{max_accel}");
        // The passes stay in the plane of row and step, between the corner and the far end.
        for i in 0..200 {
            let p = t.position(f64::from(i) * 0.05);
            assert!((p.y - 0.4).abs() < 1e-12);
            assert!(p.x >= -0.2 - r - 1e-9 && p.x <= 0.2 + r + 1e-9, "{p}");
            assert!(p.z >= 0.8 - 1e-9 && p.z <= 1.1 + 1e-9, "{p}");
        }
    }

    #[test]
    fn circle_keeps_its_radius() {
        let cfg = TrajectoryConfig::Circle {
            center_m: [1.0, 2.0, 3.0],
            radius_m: 0.2,
            period_s: 4.0,
            axis: [0.0, 1.0, 1.0],
        };
        let mut t = Trajectory::new(&cfg, Vector3::zeros(), 0);
        for i in 0..20 {
            let p = t.position(i as f64 * 0.37);
            let r = (p.coords - Vector3::new(1.0, 2.0, 3.0)).norm();
            assert!((r - 0.2).abs() < 1e-12);
        }
        let a = t.position(0.0);
        let b = t.position(4.0);
        assert!((a - b).norm() < 1e-12);
    }

    #[test]
    fn random_walk_is_hand_like_and_deterministic() {
        let cfg = TrajectoryConfig::RandomWalk {
            center_m: [0.0, 0.0, 1.0],
            radius_m: 0.2,
            speed_m_s: 0.25,
            max_accel_m_s2: 2.0,
        };
        let mut a = Trajectory::new(&cfg, Vector3::zeros(), 9);
        let mut b = Trajectory::new(&cfg, Vector3::zeros(), 9);
        let dt = 0.005;
        let mut prev = a.position(0.0);
        let mut prev_v = Vector3::zeros();
        let (mut max_speed, mut sum_speed, mut max_dist, mut max_acc) =
            (0.0f64, 0.0, 0.0f64, 0.0f64);
        let n = 60_000;
        for i in 1..=n {
            let t = i as f64 * dt;
            let p = a.position(t);
            assert_eq!(p, b.position(t));
            let v = (p - prev) / dt;
            if i > 1 {
                max_acc = max_acc.max((v - prev_v).norm() / dt);
            }
            max_speed = max_speed.max(v.norm());
            sum_speed += v.norm();
            max_dist = max_dist.max((p.coords - Vector3::new(0.0, 0.0, 1.0)).norm());
            prev = p;
            prev_v = v;
        }
        let mean_speed = sum_speed / n as f64;
        assert!((0.1..0.6).contains(&mean_speed), "mean speed {mean_speed}");
        assert!(max_speed < 2.0, "max speed {max_speed}");
        // finite differences of a bounded-acceleration path stay near the bound
        assert!(max_acc < 2.0 * 1.05, "max accel {max_acc}");
        assert!(max_dist < 0.2 + 0.1, "max distance from centre {max_dist}");
        // going back a few ms (inside the remembered step) is fine
        let p = a.position(n as f64 * dt - 0.004);
        assert!((p - prev).norm() < 0.01);
    }
}
