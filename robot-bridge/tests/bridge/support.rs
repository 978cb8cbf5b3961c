//! Shared helpers: the shipped config's task and a fresh policy for it, emulators on free
//! loopback ports, a dashboard line client, the servo program.

use actor::env::{EnvParams, PegInHoleEnv, Scenario};
use controller::task::Env;
use learner::{Learner, LearnerParams, Policy};
use robot_bridge::emulator::{Emulator, EmulatorConfig};
use std::net::{Ipv4Addr, SocketAddr};
use std::time::Duration;

/// The program the bridge will send: servoj on input registers 24-29, watchdog on int 24.
pub const SERVO_PROGRAM: &str = r#"def lac_servo():
  # joint targets from the bridge, at the controller's rate
  rtde_set_watchdog("input_int_register_24", 10, "stop")
  while True:
    q = [read_input_float_register(24), read_input_float_register(25), read_input_float_register(26), read_input_float_register(27), read_input_float_register(28), read_input_float_register(29)]
    servoj(q, 0, 0, 0.002, 0.1, 300)
  end
end
"#;

/// The shipped config's nominal task.
pub fn shipped_env() -> EnvParams {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/lac.toml");
    let cfg = lac_wire::config::load(path.as_ref()).expect("the shipped config loads");
    EnvParams::from_config(&cfg, Scenario::NOMINAL)
}

/// A freshly initialised policy of the shipped config's shapes for `env`: its mean action is a
/// small residual on the planner.
pub fn fresh_policy(env: &EnvParams, seed: u64) -> Policy {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/lac.toml");
    let cfg = lac_wire::config::load(path.as_ref()).expect("the shipped config loads");
    let params = LearnerParams {
        replay_capacity: 1,
        ..LearnerParams::from_config(&cfg.sac)
    };
    let spaces = PegInHoleEnv::new(env.clone()).spaces();
    Policy::from_learner(&Learner::new(&params, spaces, seed).expect("learner"))
}

pub fn config() -> EmulatorConfig {
    EmulatorConfig::on_loopback(Ipv4Addr::LOCALHOST)
}

pub fn start(config: EmulatorConfig) -> Emulator {
    Emulator::start(config).expect("emulator starts on loopback")
}

/// The bridge's dashboard client, unwrapped for tests.
pub struct Dashboard {
    inner: robot_bridge::link::Dashboard,
    pub greeting: String,
}

impl Dashboard {
    pub fn connect(addr: SocketAddr) -> Dashboard {
        let inner = robot_bridge::link::Dashboard::connect(addr, Duration::from_secs(2))
            .expect("dashboard connects");
        let greeting = inner.greeting().to_owned();
        Dashboard { inner, greeting }
    }

    pub fn command(&mut self, command: &str) -> String {
        self.inner.command(command).expect("dashboard answers")
    }
}

/// Sends a program to the script port and closes the connection.
pub fn send_program(addr: SocketAddr, program: &str) {
    robot_bridge::link::send_program(addr, program, Duration::from_secs(1))
        .expect("script port takes the program");
}

/// Powers on and releases the brakes through the dashboard, as an operator would.
pub fn power_up(emulator: &Emulator) {
    let mut d = Dashboard::connect(emulator.dashboard_addr());
    assert_eq!(d.command("power on"), "Powering on");
    assert_eq!(d.command("brake release"), "Brake releasing");
    assert_eq!(d.command("robotmode"), "Robotmode: RUNNING");
}

/// Polls `f` every millisecond for up to `timeout`.
pub fn wait_for(timeout: Duration, mut f: impl FnMut() -> bool) -> bool {
    let end = std::time::Instant::now() + timeout;
    while std::time::Instant::now() < end {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    f()
}
