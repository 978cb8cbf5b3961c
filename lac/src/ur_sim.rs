//! `lac ur-sim`: two emulated UR e-Series controllers in one process, one per arm, each with its
//! RTDE server, script port and dashboard server on loopback, both arms and the peg in one rapier
//! scene (`robot_bridge::emulator::coupled`), serving until SIGINT, SIGTERM or `--parent-pid`
//! going away.
//!
//! The scene is the config's: the peg at the nominal episode's start pose, the hole's mouth
//! where the nominal episode puts it (under the box's centre), the default mount. The
//! controllers start powered off, as real ones do; the dashboard powers them on.

use std::net::{Ipv4Addr, SocketAddr};
use std::path::Path;
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::Duration;

use actor::env::{EnvParams, Scenario};
use anyhow::{Context, Result, bail};
use controller::ur::Joints;
use robot_bridge::emulator::arm::{ArmModel, KinematicArm};
use robot_bridge::emulator::coupled::CoupledArms;
use robot_bridge::emulator::{Emulator, EmulatorConfig};

use crate::cli::UrSimArgs;
use crate::{config_file, print};

/// Each arm's RTDE, script and dashboard addresses.
fn addresses(args: &UrSimArgs) -> Result<[[SocketAddr; 3]; 2]> {
    if let Some(base) = args.port_base {
        if base == 0 || u32::from(base) + 5 > u32::from(u16::MAX) {
            bail!("--port-base {base}: the six ports N to N+5 must lie in 1-65535");
        }
        let at = |offset: u16| SocketAddr::from((Ipv4Addr::LOCALHOST, base + offset));
        return Ok([[at(0), at(1), at(2)], [at(3), at(4), at(5)]]);
    }
    let [ip0, ip1] = args.ips[..] else {
        bail!(
            "--ips takes two addresses, arm 0's and arm 1's (got {})",
            args.ips.len()
        );
    };
    if ip0 == ip1 {
        bail!("--ips {ip0},{ip1}: the two controllers need addresses of their own");
    }
    Ok([ip0, ip1].map(|ip| {
        let standard = EmulatorConfig::on_standard_ports(ip);
        [standard.rtde, standard.script, standard.dashboard]
    }))
}

/// `lac ur-sim`.
pub fn run(args: &UrSimArgs, config: Option<&Path>) -> Result<ExitCode> {
    let path = config_file::locate(config)?;
    let cfg = lac_wire::config::load(&path)?;
    let addresses = addresses(args)?;
    let latency = Duration::try_from_secs_f64(args.latency_ms * 1e-3).map_err(|_| {
        anyhow::anyhow!(
            "--latency-ms {}: must be finite and non-negative",
            args.latency_ms
        )
    })?;
    let env = EnvParams::from_config(&cfg, Scenario::NOMINAL);
    let object = env.start_pose();
    let hole = env.nominal_mouth(&env.target_center);
    let mut arm = 0;
    let configs = addresses.map(|[rtde, script, dashboard]| {
        let defaults = EmulatorConfig::on_loopback(Ipv4Addr::LOCALHOST);
        let config = EmulatorConfig {
            rtde,
            script,
            dashboard,
            command_latency: latency,
            force_noise: [args.force_noise, defaults.force_noise[1]],
            seed: args.seed.wrapping_add(arm),
            ..defaults
        };
        arm += 1;
        config
    });
    let (configs, models): ([EmulatorConfig; 2], [Box<dyn ArmModel>; 2]) = if args.kinematic {
        let q = env
            .scene
            .layout
            .joints_for(&object)
            .context("the arms cannot reach the peg's start pose")?;
        let tool = env.scene.layout.chain().arms[0].tool;
        let mut arm = 0;
        let configs = configs.map(|config| {
            let config = EmulatorConfig {
                initial_q: std::array::from_fn(|j| q[arm][j]),
                tcp: tool,
                ..config
            };
            arm += 1;
            config
        });
        let models = configs.clone().map(|c| {
            let q = Joints::from_row_slice(&c.initial_q);
            Box::new(KinematicArm::new(c.arm, q)) as Box<dyn ArmModel>
        });
        (configs, models)
    } else {
        let coupled = CoupledArms::new(&env.scene, &object, &hole, args.seed)
            .context("cannot build the coupled scene")?;
        let configs = coupled.view.emulator_configs(configs);
        (
            configs,
            coupled.arms.map(|a| Box::new(a) as Box<dyn ArmModel>),
        )
    };
    // Both configs are checked before either controller listens.
    for (arm, config) in configs.iter().enumerate() {
        config.validate().with_context(|| format!("arm {arm}"))?;
    }
    let stop = crate::distributed::stop_flag(args.parent_pid)?;
    // The controllers' threads real-time, as on a real controller (inherited by the threads
    // their servers start for each connection).
    let (started, refused) = crate::priority::run_realtime(crate::priority::EMULATOR, || {
        let mut emulators = Vec::with_capacity(2);
        for (arm, (config, model)) in configs.into_iter().zip(models).enumerate() {
            let emulator = Emulator::start_with_arm(config, model)
                .with_context(|| format!("cannot start arm {arm}'s controller"))?;
            emulators.push(emulator);
        }
        anyhow::Ok(emulators)
    })
    .context("the controllers' threads")?;
    let emulators = started?;
    if let Some(e) = refused {
        eprintln!(
            "lac ur-sim: the controllers run at normal priority ({e}); run as root or with CAP_SYS_NICE for real-time scheduling"
        );
    }
    for (arm, e) in emulators.iter().enumerate() {
        print(format_args!(
            "arm {arm}: RTDE {}, script {}, dashboard {}",
            e.rtde_addr(),
            e.script_addr(),
            e.dashboard_addr()
        ))?;
    }
    let physics = if args.kinematic {
        "kinematic arms, no contact"
    } else {
        "both arms and the peg in one scene"
    };
    eprintln!(
        "lac ur-sim: two UR5e controllers ({physics}), powered off until their dashboards power \
         them on; Ctrl-C stops them"
    );
    while !stop.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(50));
    }
    for e in emulators {
        e.shutdown();
    }
    Ok(ExitCode::SUCCESS)
}
