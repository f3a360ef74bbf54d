//! Procedural human motions for synthetic footage: walk and jog cycles with counter-swinging
//! arms and torso, a turn on the spot, and arm raises. Angles follow the sign conventions of
//! `model::skeleton` (Rx+ tips a hanging limb backward, Rz+ swings it towards the body's left).

use crate::model::Pose;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::TAU;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Motion {
    Walk,
    Jog,
    Turn,
    Arms,
}

impl std::str::FromStr for Motion {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s {
            "walk" => Motion::Walk,
            "jog" => Motion::Jog,
            "turn" => Motion::Turn,
            "arms" => Motion::Arms,
            _ => return Err(format!("unknown motion `{s}` (walk, jog, turn, arms)")),
        })
    }
}

/// Per-clip randomisation of a motion.
#[derive(Clone, Debug)]
pub struct MotionParams {
    pub motion: Motion,
    /// Facing direction (rotation about y; 0 faces the +z camera).
    pub heading: f64,
    /// Ground position at t = 0 and velocity (metres, metres per second) in x and z.
    pub start: [f64; 2],
    pub velocity: [f64; 2],
    /// Height of the root above its rest height.
    pub lift: f64,
    pub period: f64,
    pub phase: f64,
    /// Amplitude factor of the swings.
    pub amplitude: f64,
}

impl MotionParams {
    /// Random parameters such that the actor's path (over `duration` seconds) stays within
    /// `room` metres of the origin in x.
    pub fn sample(motion: Motion, rng: &mut ChaCha8Rng, duration: f64, room: f64) -> MotionParams {
        let side = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
        let (heading, speed, period): (f64, f64, f64) = match motion {
            Motion::Walk => (
                side * rng.gen_range(0.6..1.2),
                rng.gen_range(1.1..1.5),
                rng.gen_range(1.0..1.2),
            ),
            Motion::Jog => (
                side * rng.gen_range(0.6..1.2),
                rng.gen_range(2.0..2.6),
                rng.gen_range(0.66..0.78),
            ),
            Motion::Turn => (rng.gen_range(-0.5..0.5), 0.0, duration.max(1.0)),
            Motion::Arms => (rng.gen_range(-0.4..0.4), 0.0, rng.gen_range(2.0..2.8)),
        };
        let dir = [heading.sin(), heading.cos()];
        // Keep the whole path in the room: a long clip slows the actor down.
        let travel = (speed * duration).min(2.0 * room / dir[0].abs().max(0.3));
        let v = if duration > 0.0 {
            travel / duration
        } else {
            0.0
        };
        MotionParams {
            motion,
            heading,
            start: [-dir[0] * travel / 2.0, -dir[1] * travel / 2.0],
            velocity: [dir[0] * v, dir[1] * v],
            lift: 0.0,
            period,
            phase: rng.gen_range(0.0..TAU),
            amplitude: rng.gen_range(0.85..1.15),
        }
    }

    /// The pose at time t (seconds).
    pub fn pose(&self, t: f64) -> Pose {
        let mut p = Pose::standing();
        let mut set = |name: &str, v: f64| p.0[Pose::dof(name).expect("known DOF")] = v;
        let ph = TAU * t / self.period + self.phase;
        let a = self.amplitude;
        let (s, c) = (ph.sin(), ph.cos());
        let mut yaw = self.heading;
        let mut bob = 0.0;
        match self.motion {
            Motion::Walk | Motion::Jog => {
                let jog = self.motion == Motion::Jog;
                let (hip, knee, arm, elbow) = if jog {
                    (0.55, 1.1, 0.5, 1.4)
                } else {
                    (0.4, 0.65, 0.3, 0.25)
                };
                set("l_hip.x", -a * hip * s);
                set("r_hip.x", a * hip * s);
                // The knee bends while its leg swings forward (cos φ > 0 for the left leg).
                set("l_knee", 0.08 + a * knee * c.max(0.0).powf(1.3));
                set("r_knee", 0.08 + a * knee * (-c).max(0.0).powf(1.3));
                set("l_shoulder.x", a * arm * s);
                set("r_shoulder.x", -a * arm * s);
                set("l_elbow", elbow + 0.15 * a * (1.0 + s));
                set("r_elbow", elbow + 0.15 * a * (1.0 - s));
                set("spine.y", 0.07 * a * s);
                set("spine.x", if jog { 0.15 } else { 0.04 });
                set("neck.x", if jog { -0.1 } else { 0.0 });
                bob = if jog { 0.03 } else { 0.015 } * (2.0 * ph).cos();
            }
            Motion::Turn => {
                yaw += TAU * t / self.period;
                let step = (2.0 * TAU * t / self.period * 3.0).sin();
                set("l_hip.x", -0.15 * step.max(0.0));
                set("r_hip.x", -0.15 * (-step).max(0.0));
                set("l_knee", 0.05 + 0.3 * step.max(0.0));
                set("r_knee", 0.05 + 0.3 * (-step).max(0.0));
                set("l_shoulder.z", -0.35);
                set("r_shoulder.z", 0.35);
                set("l_elbow", 0.5);
                set("r_elbow", 0.5);
            }
            Motion::Arms => {
                let up_l = 0.5 * (1.0 - c);
                let up_r = 0.5 * (1.0 - (ph + 1.4).cos());
                set("l_shoulder.z", -0.6 + 2.1 * a * up_l);
                set("r_shoulder.z", 0.6 - 2.1 * a * up_r);
                set("l_shoulder.x", -0.6 * up_r);
                set("r_shoulder.x", -0.6 * up_l);
                set("l_elbow", 0.2 + 0.9 * up_r);
                set("r_elbow", 0.2 + 0.9 * up_l);
                set("spine.z", 0.06 * s);
                set("neck.y", 0.25 * s);
            }
        }
        set("root.tx", self.start[0] + self.velocity[0] * t);
        set("root.tz", self.start[1] + self.velocity[1] * t);
        set("root.ty", self.lift + bob);
        set("root.ry", yaw);
        p
    }
}
