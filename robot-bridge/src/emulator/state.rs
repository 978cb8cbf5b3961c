//! The emulated controller itself: robot, safety and program states, the input registers, and
//! the 500 Hz control period that applies inputs, runs the watchdog, steps the arm and reads the
//! force sensor. The servers read and change it under one lock.

use super::EmulatorConfig;
use super::arm::{ArmCommand, ArmModel};
use super::script::{ServoProgram, WatchdogAction};
use super::variables::{Input, Output, REGISTERS};
use crate::frames::ur_base;
use crate::rtde::Value;
use controller::ur::{JointLimits, Joints, Ur5e};
use nalgebra::{Isometry3, Vector3};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use std::collections::{HashMap, VecDeque};

/// UR robot modes (the guide's `robot_mode`), those the emulator passes through.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobotMode {
    /// 3, powered off.
    PowerOff = 3,
    /// 5, powered on, brakes engaged.
    Idle = 5,
    /// 7, brakes released, ready to move.
    Running = 7,
}

impl RobotMode {
    /// The dashboard's name for it.
    pub fn name(self) -> &'static str {
        match self {
            RobotMode::PowerOff => "POWER_OFF",
            RobotMode::Idle => "IDLE",
            RobotMode::Running => "RUNNING",
        }
    }
}

/// UR safety modes (the guide's `safety_mode`), those the emulator passes through.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SafetyMode {
    /// 1.
    Normal = 1,
    /// 3.
    ProtectiveStop = 3,
}

impl SafetyMode {
    /// The dashboard's name for it.
    pub fn name(self) -> &'static str {
        match self {
            SafetyMode::Normal => "NORMAL",
            SafetyMode::ProtectiveStop => "PROTECTIVE_STOP",
        }
    }
}

/// UR program runtime states (the guide's `runtime_state`), those the emulator passes through.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RuntimeState {
    /// 1.
    Stopped = 1,
    /// 2.
    Playing = 2,
    /// 4.
    Paused = 4,
}

impl RuntimeState {
    /// The dashboard's `programState` name for it.
    pub fn name(self) -> &'static str {
        match self {
            RuntimeState::Stopped => "STOPPED",
            RuntimeState::Playing => "PLAYING",
            RuntimeState::Paused => "PAUSED",
        }
    }
}

/// The controller's state, shared by the control thread and the servers.
pub(crate) struct ControllerState {
    arm: Box<dyn ArmModel>,
    kinematics: Ur5e,
    pub(crate) robot_mode: RobotMode,
    pub(crate) safety_mode: SafetyMode,
    pub(crate) runtime: RuntimeState,
    doubles: [f64; REGISTERS],
    ints: [i32; REGISTERS],
    bits: [bool; 64],
    owners: HashMap<Input, u64>,
    pending: VecDeque<(f64, Vec<(Input, Value)>)>,
    pub(crate) program: Option<ServoProgram>,
    pub(crate) program_error: Option<String>,
    watchdog_fed_at: f64,
    time: f64,
    ticks: u64,
    target: Joints,
    wrench: [f64; 6],
    pub(crate) stop_reason: Option<String>,
    rng: StdRng,
    latency: f64,
    force_noise: [f64; 2],
    force_limit: f64,
}

impl ControllerState {
    pub(crate) fn new(config: &EmulatorConfig, arm: Box<dyn ArmModel>) -> Self {
        let q = arm.joints();
        Self {
            arm,
            kinematics: Ur5e::new(ur_base(&Isometry3::identity()), config.tcp),
            robot_mode: if config.start_running {
                RobotMode::Running
            } else {
                RobotMode::PowerOff
            },
            safety_mode: SafetyMode::Normal,
            runtime: RuntimeState::Stopped,
            doubles: [0.0; REGISTERS],
            ints: [0; REGISTERS],
            bits: [false; 64],
            owners: HashMap::new(),
            pending: VecDeque::new(),
            program: None,
            program_error: None,
            watchdog_fed_at: 0.0,
            time: 0.0,
            ticks: 0,
            target: q,
            wrench: [0.0; 6],
            stop_reason: None,
            rng: StdRng::seed_from_u64(config.seed),
            latency: config.command_latency.as_secs_f64(),
            force_noise: config.force_noise,
            force_limit: config.force_limit,
        }
    }

    /// One control period: due inputs applied, watchdog checked, the arm stepped (a fault of its
    /// model trips a protective stop), the sensor read.
    pub(crate) fn tick(&mut self, dt: f64) {
        self.time += dt;
        self.ticks += 1;
        while self.pending.front().is_some_and(|(at, _)| *at <= self.time) {
            let (_, writes) = self.pending.pop_front().expect("checked");
            self.apply(&writes);
        }
        if self.runtime == RuntimeState::Playing {
            self.check_watchdog();
        }
        let command = self.command();
        self.arm.step(dt, &command);
        if self.safety_mode == SafetyMode::Normal
            && let Some(fault) = self.arm.fault()
        {
            let reason = format!("arm model fault: {fault}");
            self.protective_stop(reason);
        }
        self.target = match command {
            ArmCommand::Servo(q) => q,
            ArmCommand::Hold => self.arm.joints(),
        };
        let truth = self.arm.tcp_wrench();
        for (i, w) in self.wrench.iter_mut().enumerate() {
            let sigma = self.force_noise[i / 3];
            *w = truth[i] + sigma * gaussian(&mut self.rng);
        }
        let force = Vector3::new(self.wrench[0], self.wrench[1], self.wrench[2]).norm();
        if force > self.force_limit && self.safety_mode == SafetyMode::Normal {
            self.protective_stop(format!(
                "measured force {force:.1} N over the limit {:.1} N",
                self.force_limit
            ));
        }
    }

    fn command(&mut self) -> ArmCommand {
        let moving = self.runtime == RuntimeState::Playing
            && self.robot_mode == RobotMode::Running
            && self.safety_mode == SafetyMode::Normal;
        let Some(program) = self.program.as_ref().filter(|_| moving) else {
            return ArmCommand::Hold;
        };
        let q = Joints::from_fn(|j, _| self.doubles[program.targets[j]]);
        let limits = JointLimits::UR5E;
        if let Some(j) = (0..6).find(|&j| !(limits.min[j]..=limits.max[j]).contains(&q[j])) {
            self.protective_stop(format!(
                "joint {j} target {} rad outside [{}, {}]",
                q[j], limits.min[j], limits.max[j]
            ));
            return ArmCommand::Hold;
        }
        ArmCommand::Servo(q)
    }

    fn check_watchdog(&mut self) {
        let Some(w) = self.program.as_ref().and_then(|p| p.watchdog) else {
            return;
        };
        if self.time - self.watchdog_fed_at <= 1.0 / w.frequency {
            return;
        }
        let stale = format!(
            "RTDE watchdog: {:?} not updated within {:.3} s",
            w.input,
            1.0 / w.frequency
        );
        match w.action {
            WatchdogAction::Ignore => {}
            WatchdogAction::Pause => {
                self.runtime = RuntimeState::Paused;
                self.program_error = Some(stale);
            }
            WatchdogAction::Stop => {
                self.runtime = RuntimeState::Stopped;
                self.program_error = Some(stale);
            }
        }
    }

    fn apply(&mut self, writes: &[(Input, Value)]) {
        let fed = self
            .program
            .as_ref()
            .and_then(|p| p.watchdog)
            .map(|w| w.input);
        for &(input, value) in writes {
            match (input, value) {
                (Input::Double(n), Value::Double(x)) => self.doubles[n] = x,
                (Input::Int(n), Value::Int32(x)) => self.ints[n] = x,
                (Input::Bit(n), Value::Bool(b)) => self.bits[n - 64] = b,
                _ => continue,
            }
            if Some(input) == fed {
                self.watchdog_fed_at = self.time;
            }
        }
    }

    /// Queues input writes to take effect after the command latency.
    pub(crate) fn queue_inputs(&mut self, writes: Vec<(Input, Value)>) {
        self.pending.push_back((self.time + self.latency, writes));
    }

    /// For each of `inputs`, whether a session other than `owner` writes it.
    pub(crate) fn inputs_in_use(&self, inputs: &[Input], owner: u64) -> Vec<bool> {
        inputs
            .iter()
            .map(|i| self.owners.get(i).is_some_and(|o| *o != owner))
            .collect()
    }

    /// Records `owner` as the writer of `inputs`.
    pub(crate) fn claim_inputs(&mut self, inputs: &[Input], owner: u64) {
        for i in inputs {
            self.owners.insert(*i, owner);
        }
    }

    /// Frees every input `owner` writes.
    pub(crate) fn release_inputs(&mut self, owner: u64) {
        self.owners.retain(|_, o| *o != owner);
    }

    /// Trips a protective stop: the program pauses, the arm brings itself to rest and holds.
    pub(crate) fn protective_stop(&mut self, reason: String) {
        self.safety_mode = SafetyMode::ProtectiveStop;
        if self.runtime != RuntimeState::Stopped {
            self.runtime = RuntimeState::Paused;
        }
        self.stop_reason = Some(reason);
    }

    /// Starts or resumes the loaded program if the robot is ready (the watchdog counts from now).
    pub(crate) fn play(&mut self) -> bool {
        let ready = self.program.is_some()
            && self.robot_mode == RobotMode::Running
            && self.safety_mode == SafetyMode::Normal;
        if ready {
            self.runtime = RuntimeState::Playing;
            self.watchdog_fed_at = self.time;
            self.program_error = None;
        }
        ready
    }

    /// Control periods run so far.
    pub(crate) fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Joint positions now, rad.
    pub(crate) fn joints(&self) -> Joints {
        self.arm.joints()
    }

    /// The current value of an output variable.
    pub(crate) fn output(&self, out: Output) -> Value {
        let v6 = |j: Joints| Value::Vector6d(std::array::from_fn(|i| j[i]));
        match out {
            Output::Timestamp => Value::Double(self.time),
            Output::TargetQ => v6(self.target),
            Output::ActualQ => v6(self.arm.joints()),
            Output::ActualQd => v6(self.arm.joint_velocities()),
            Output::ActualTcpPose => {
                let pose = self.kinematics.forward(&self.arm.joints());
                let p = pose.translation.vector;
                let r = pose.rotation.scaled_axis();
                Value::Vector6d([p.x, p.y, p.z, r.x, r.y, r.z])
            }
            Output::ActualTcpForce => Value::Vector6d(self.wrench),
            Output::RobotMode => Value::Int32(self.robot_mode as i32),
            Output::SafetyMode => Value::Int32(self.safety_mode as i32),
            Output::SafetyStatusBits => Value::Uint32(match self.safety_mode {
                SafetyMode::Normal => 1,
                SafetyMode::ProtectiveStop => 1 << 2,
            }),
            Output::RuntimeState => Value::Uint32(self.runtime as u32),
            Output::RobotStatusBits => {
                let power = u32::from(self.robot_mode != RobotMode::PowerOff);
                let running = u32::from(self.runtime == RuntimeState::Playing);
                Value::Uint32(power | running << 1)
            }
            Output::InputDouble(n) => Value::Double(self.doubles[n]),
            Output::InputInt(n) => Value::Int32(self.ints[n]),
            Output::InputBit(n) => Value::Bool(self.bits[n - 64]),
        }
    }
}

/// A standard normal sample (Box-Muller).
fn gaussian(rng: &mut StdRng) -> f64 {
    let u1 = 1.0 - rng.random::<f64>();
    let u2 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}
