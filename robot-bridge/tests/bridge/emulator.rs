//! The client against the emulator over real loopback TCP: negotiation, recipes, a 500 Hz stream,
//! joint targets through input registers, the watchdog, protective stops, latency, faults and
//! partial reads. Every wait is bounded.

use crate::support::{self, Dashboard, SERVO_PROGRAM, power_up, send_program, wait_for};
use controller::ur::{JointLimits, Joints, Ur5e};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use robot_bridge::client::{
    ClientConfig, ClientError, RobotState, RtdeClient, STATE_OUTPUTS, joint_target_inputs,
    joint_target_values,
};
use robot_bridge::emulator::script::{ProgramError, WatchdogAction, parse_program};
use robot_bridge::emulator::variables::Input;
use robot_bridge::emulator::{Emulator, EmulatorConfig, EmulatorError, RuntimeState, SafetyMode};
use robot_bridge::rtde::frame::FrameReader;
use robot_bridge::rtde::{ClientPackage, DataType, FieldType, ServerPackage, Value, WarningLevel};
use std::io::{Read, Write};
use std::net::{Ipv4Addr, SocketAddr, TcpListener, TcpStream};
use std::time::{Duration, Instant};

fn connect(addr: SocketAddr) -> RtdeClient {
    RtdeClient::connect(addr, ClientConfig::default()).expect("client connects and negotiates v2")
}

fn state(client: &mut RtdeClient) -> RobotState {
    let p = client.receive().expect("a data package");
    RobotState::from_values(client.output_recipe().unwrap(), &p.values).unwrap()
}

#[test]
fn the_client_negotiates_v2_and_reads_an_e_series_version() {
    let emulator = support::start(support::config());
    let mut client = connect(emulator.rtde_addr());
    let v = client.controller_version().unwrap();
    assert_eq!((v.major, v.minor, v.bugfix), (5, 15, 2));
    assert!(v.is_e_series());
    assert_eq!(v.max_frequency(), 500.0);
}

/// The raw replies, checked package by package against the guide.
#[test]
fn the_server_answers_not_found_in_use_and_refuses_protocol_v1() {
    let emulator = support::start(support::config());
    let raw = TcpStream::connect(emulator.rtde_addr()).unwrap();
    raw.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let mut reader = FrameReader::new(raw.try_clone().unwrap());
    let mut writer = raw.try_clone().unwrap();
    let mut ask = |p: ClientPackage| {
        let mut b = Vec::new();
        p.encode(&mut b).unwrap();
        writer.write_all(&b).unwrap();
        ServerPackage::decode(reader.read_package().unwrap()).unwrap()
    };
    assert_eq!(
        ask(ClientPackage::RequestProtocolVersion { version: 1 }),
        ServerPackage::ProtocolVersion { accepted: false }
    );
    assert_eq!(
        ask(ClientPackage::RequestProtocolVersion { version: 2 }),
        ServerPackage::ProtocolVersion { accepted: true }
    );
    assert_eq!(
        ask(ClientPackage::SetupOutputs {
            frequency: 125.0,
            names: vec![
                "actual_q".into(),
                "no_such_variable".into(),
                "robot_mode".into()
            ],
        }),
        ServerPackage::SetupOutputs {
            recipe_id: 0,
            types: vec![
                FieldType::Data(DataType::Vector6d),
                FieldType::NotFound,
                FieldType::Data(DataType::Int32),
            ],
        }
    );
    assert_eq!(
        ask(ClientPackage::SetupInputs {
            names: vec![
                "input_double_register_24".into(),
                "input_int_register_24".into()
            ],
        }),
        ServerPackage::SetupInputs {
            recipe_id: 1,
            types: vec![
                FieldType::Data(DataType::Double),
                FieldType::Data(DataType::Int32)
            ],
        }
    );

    // A second client may not write the registers the first one holds.
    let mut other = connect(emulator.rtde_addr());
    let err = other
        .setup_inputs(&["input_double_register_25", "input_int_register_24"])
        .unwrap_err();
    assert!(
        matches!(&err, ClientError::RecipeRefused { setup: "inputs", reason } if reason == "input_int_register_24 IN_USE"),
        "{err}"
    );
    // And the client API reports NOT_FOUND by name.
    let err = other
        .setup_outputs(&["actual_q", "bogus"], 125.0)
        .unwrap_err();
    assert!(
        matches!(&err, ClientError::RecipeRefused { setup: "outputs", reason } if reason == "bogus NOT_FOUND"),
        "{err}"
    );
    // The registers are free again once the first client leaves.
    raw.shutdown(std::net::Shutdown::Both).unwrap();
    assert!(wait_for(Duration::from_secs(2), || {
        other.setup_inputs(&["input_int_register_24"]).is_ok()
    }));
}

#[test]
fn an_output_frequency_over_the_controllers_rate_is_refused_with_a_text_message() {
    let emulator = support::start(support::config());
    let mut client = connect(emulator.rtde_addr());
    let err = client.setup_outputs(&["actual_q"], 1000.0).unwrap_err();
    assert!(matches!(err, ClientError::RecipeRefused { .. }), "{err}");
    let texts = client.take_text_messages();
    assert_eq!(texts.len(), 1);
    assert_eq!(texts[0].level, WarningLevel::Error);
    assert!(texts[0].message.contains("1000"), "{}", texts[0].message);

    // A CB3 (major version 3) streams at 125 Hz at most.
    let cb3 = support::start(EmulatorConfig {
        version: robot_bridge::rtde::ControllerVersion {
            major: 3,
            minor: 15,
            bugfix: 8,
            build: 0,
        },
        ..support::config()
    });
    let mut client = connect(cb3.rtde_addr());
    assert!(!client.controller_version().unwrap().is_e_series());
    assert!(client.setup_outputs(&["actual_q"], 500.0).is_err());
    client.setup_outputs(&["actual_q"], 125.0).unwrap();
}

#[test]
fn the_emulator_streams_at_500_hz_for_a_second() {
    let emulator = support::start(support::config());
    let mut client = connect(emulator.rtde_addr());
    client.setup_outputs(&STATE_OUTPUTS, 500.0).unwrap();
    client.start().unwrap();
    // Let the stream settle, then count for one second.
    let settle = Instant::now() + Duration::from_millis(100);
    while Instant::now() < settle {
        client.receive().unwrap();
    }
    let recipe = client.output_recipe().unwrap().clone();
    let mut values = Vec::with_capacity(recipe.types().len());
    let buffer = values.as_ptr();
    let mut arrivals = Vec::with_capacity(1000);
    let mut stamps = Vec::with_capacity(1000);
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(1) {
        client.receive_into(&mut values).unwrap();
        arrivals.push(Instant::now());
        stamps.push(RobotState::from_values(&recipe, &values).unwrap().timestamp);
    }
    assert_eq!(
        values.as_ptr(),
        buffer,
        "receive_into reused the caller's buffer"
    );
    let seconds = t0.elapsed().as_secs_f64();
    let rate = arrivals.len() as f64 / seconds;
    let mut gaps: Vec<f64> = arrivals
        .windows(2)
        .map(|w| (w[1] - w[0]).as_secs_f64() * 1e6)
        .collect();
    gaps.sort_by(f64::total_cmp);
    let p50 = gaps[gaps.len() / 2];
    let p99 = gaps[gaps.len() * 99 / 100];
    eprintln!(
        "500 Hz stream: {} packages in {seconds:.3} s = {rate:.1} Hz; inter-arrival p50 {p50:.0} µs, p99 {p99:.0} µs, max {:.0} µs",
        arrivals.len(),
        gaps[gaps.len() - 1]
    );
    assert!((450.0..=510.0).contains(&rate), "rate {rate:.1} Hz");
    assert!(
        stamps.windows(2).all(|w| w[1] > w[0]),
        "each package is a newer control period"
    );
    client.pause().unwrap();
}

#[test]
fn a_client_that_fell_behind_skips_to_the_newest_state_and_counts_what_it_skipped() {
    let emulator = support::start(support::config());
    let mut client = connect(emulator.rtde_addr());
    client.setup_outputs(&STATE_OUTPUTS, 500.0).unwrap();
    client.start().unwrap();
    let recipe = client.output_recipe().unwrap().clone();
    let mut values = Vec::with_capacity(recipe.types().len());
    let stamp = |values: &[Value]| RobotState::from_values(&recipe, values).unwrap().timestamp;
    client.receive_into(&mut values).unwrap();
    let before = stamp(&values);
    // 100 ms without reading: about 50 packages wait in the socket.
    std::thread::sleep(Duration::from_millis(100));
    let (_, skipped) = client.receive_latest_into(&mut values).unwrap();
    let newest = stamp(&values);
    assert!(
        newest - before >= 0.08,
        "read {:.1} ms after the last state, not the newest",
        (newest - before) * 1e3
    );
    assert!(skipped >= 30, "skipped {skipped} packages");
    // Nothing older is left: the next package is the controller's next period.
    client.receive_into(&mut values).unwrap();
    let next = stamp(&values);
    assert!(
        next > newest && next - newest < 0.01,
        "the next package is {:.1} ms after the newest",
        (next - newest) * 1e3
    );
    client.pause().unwrap();
}

#[test]
fn joint_targets_in_input_registers_move_actual_q_within_the_speed_limits() {
    let emulator = support::start(support::config());
    let mut client = connect(emulator.rtde_addr());
    client.setup_outputs(&STATE_OUTPUTS, 500.0).unwrap();
    let inputs = client.setup_inputs(&joint_target_inputs()).unwrap();
    client.start().unwrap();
    let start = state(&mut client).actual_q;
    let mut target = start;
    target[0] += 0.5;
    target[2] -= 0.3;
    target[5] += 1.0;
    let mut counter = 0;
    client
        .send_inputs(&inputs, &joint_target_values(&target, counter))
        .unwrap();
    power_up(&emulator);
    let sent_at = state(&mut client).timestamp;
    send_program(emulator.script_addr(), SERVO_PROGRAM);

    let vmax = JointLimits::UR5E.max_velocity;
    let ur_base = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
    );
    let kinematics = Ur5e::new(ur_base, Isometry3::identity());
    let mut last: Option<RobotState> = None;
    let mut peak = [0.0f64; 6];
    let t0 = Instant::now();
    let reached = loop {
        counter += 1;
        client
            .send_inputs(&inputs, &joint_target_values(&target, counter))
            .unwrap();
        let s = state(&mut client);
        for j in 0..6 {
            assert!(
                s.actual_qd[j].abs() <= vmax[j] + 1e-9,
                "joint {j} at {} rad/s",
                s.actual_qd[j]
            );
            peak[j] = peak[j].max(s.actual_qd[j].abs());
        }
        if let Some(prev) = last {
            let dt = s.timestamp - prev.timestamp;
            if dt > 0.0 {
                for (j, limit) in vmax.iter().enumerate() {
                    let v = (s.actual_q[j] - prev.actual_q[j]).abs() / dt;
                    assert!(v <= limit * (1.0 + 1e-6), "joint {j} moved at {v} rad/s");
                }
            }
        }
        let pose = kinematics.forward(&Joints::from_row_slice(&s.actual_q));
        let p = pose.translation.vector;
        let r = pose.rotation.scaled_axis();
        let expected = [p.x, p.y, p.z, r.x, r.y, r.z];
        for (got, want) in s.actual_tcp_pose.iter().zip(expected) {
            assert!((got - want).abs() < 1e-9, "TCP pose from FK");
        }
        last = Some(s);
        if (0..6).all(|j| (s.actual_q[j] - target[j]).abs() < 1e-4) {
            break s.timestamp;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(3),
            "arm did not reach the target"
        );
    };
    // Joint 6 moves 1 rad: at 180°/s that takes at least 1/π s.
    let took = reached - sent_at;
    eprintln!("target reached after {took:.3} s; peak joint speeds {peak:?} rad/s");
    assert!(took >= 1.0 / std::f64::consts::PI, "too fast: {took}");
    assert!(
        (peak[5] - vmax[5]).abs() < 1e-6,
        "joint 6 ran at its speed limit"
    );
    for j in [1, 3, 4] {
        assert_eq!(peak[j], 0.0, "joint {} had no reason to move", j + 1);
    }
}

#[test]
fn the_watchdog_stops_the_program_when_the_client_stops_writing() {
    let emulator = support::start(EmulatorConfig {
        start_running: true,
        ..support::config()
    });
    let mut client = connect(emulator.rtde_addr());
    let inputs = client.setup_inputs(&joint_target_inputs()).unwrap();
    client.start().unwrap();
    let q = emulator.status().q;
    client
        .send_inputs(&inputs, &joint_target_values(&q, 0))
        .unwrap();
    send_program(emulator.script_addr(), SERVO_PROGRAM);
    assert!(wait_for(Duration::from_secs(2), || emulator
        .status()
        .runtime
        == RuntimeState::Playing));
    // Keep feeding for a while: the program keeps running.
    for i in 1..=20 {
        client
            .send_inputs(&inputs, &joint_target_values(&q, i))
            .unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(emulator.status().runtime, RuntimeState::Playing);
    // Stop feeding: within the watchdog's 100 ms (10 Hz) the program stops.
    let stopped_at = Instant::now();
    assert!(wait_for(Duration::from_secs(1), || emulator
        .status()
        .runtime
        == RuntimeState::Stopped));
    let after = stopped_at.elapsed();
    assert!(
        after >= Duration::from_millis(80),
        "stopped too early: {after:?}"
    );
    let error = emulator.status().program_error.unwrap();
    assert!(error.contains("watchdog"), "{error}");
}

#[test]
fn a_joint_target_outside_the_limits_trips_a_protective_stop_that_the_dashboard_unlocks() {
    let emulator = support::start(EmulatorConfig {
        start_running: true,
        ..support::config()
    });
    let mut client = connect(emulator.rtde_addr());
    client.setup_outputs(&STATE_OUTPUTS, 250.0).unwrap();
    let inputs = client.setup_inputs(&joint_target_inputs()).unwrap();
    client.start().unwrap();
    let mut target = emulator.status().q;
    target[2] = 4.0; // the elbow is limited to ±π
    client
        .send_inputs(&inputs, &joint_target_values(&target, 1))
        .unwrap();
    send_program(emulator.script_addr(), SERVO_PROGRAM);
    let deadline = Instant::now() + Duration::from_secs(2);
    let s = loop {
        let s = state(&mut client);
        if s.safety_mode == SafetyMode::ProtectiveStop as i32 {
            break s;
        }
        assert!(Instant::now() < deadline, "no protective stop");
    };
    assert_eq!(s.runtime_state, RuntimeState::Paused as u32);
    let reason = emulator.status().stop_reason.unwrap();
    assert!(reason.contains("joint 2"), "{reason}");
    let mut d = Dashboard::connect(emulator.dashboard_addr());
    assert_eq!(d.command("safetystatus"), "Safetystatus: PROTECTIVE_STOP");
    assert_eq!(
        d.command("unlock protective stop"),
        "Protective stop releasing"
    );
    assert_eq!(d.command("safetymode"), "Safetymode: NORMAL");
    let held = emulator.status().q;
    assert!(held.iter().all(|x| x.is_finite()));
}

#[test]
fn an_explicit_protective_stop_holds_the_arm() {
    let emulator = support::start(EmulatorConfig {
        start_running: true,
        ..support::config()
    });
    let mut client = connect(emulator.rtde_addr());
    let inputs = client.setup_inputs(&joint_target_inputs()).unwrap();
    client.start().unwrap();
    let mut target = emulator.status().q;
    target[0] += 2.0;
    send_program(emulator.script_addr(), SERVO_PROGRAM);
    assert!(wait_for(Duration::from_secs(2), || emulator
        .status()
        .runtime
        == RuntimeState::Playing));
    client
        .send_inputs(&inputs, &joint_target_values(&target, 1))
        .unwrap();
    std::thread::sleep(Duration::from_millis(100));
    emulator.protective_stop("test");
    // Joints decelerate at 40 rad/s² from at most π rad/s: at rest within 0.1 s.
    std::thread::sleep(Duration::from_millis(150));
    let a = emulator.status().q;
    std::thread::sleep(Duration::from_millis(100));
    let b = emulator.status().q;
    assert_eq!(a, b, "the arm holds still in a protective stop");
    assert!(a[0] < target[0] - 0.5, "it stopped short of the target");
}

#[test]
fn inputs_take_effect_after_the_configured_command_latency() {
    let emulator = support::start(EmulatorConfig {
        command_latency: Duration::from_millis(100),
        ..support::config()
    });
    let mut client = connect(emulator.rtde_addr());
    client
        .setup_outputs(&["timestamp", "input_double_register_30"], 500.0)
        .unwrap();
    let inputs = client.setup_inputs(&["input_double_register_30"]).unwrap();
    client.start().unwrap();
    let before = client.receive().unwrap().values[0].as_f64().unwrap();
    client.send_inputs(&inputs, &[Value::Double(7.5)]).unwrap();
    let deadline = Instant::now() + Duration::from_secs(2);
    let seen = loop {
        let p = client.receive().unwrap();
        if p.values[1] == Value::Double(7.5) {
            break p.values[0].as_f64().unwrap();
        }
        assert!(Instant::now() < deadline, "the input never took effect");
    };
    let delay = seen - before;
    eprintln!(
        "input visible {:.1} ms (controller time) after it was sent",
        delay * 1e3
    );
    assert!((0.1..0.2).contains(&delay), "delay {delay}");
}

#[test]
fn the_emulator_killed_mid_stream_gives_the_client_a_clear_error_and_a_new_client_reconnects() {
    let emulator = support::start(support::config());
    let addr = emulator.rtde_addr();
    let mut client = connect(addr);
    client.setup_outputs(&STATE_OUTPUTS, 500.0).unwrap();
    client.start().unwrap();
    for _ in 0..50 {
        client.receive().unwrap();
    }
    let killed = Instant::now();
    emulator.shutdown();
    let err = loop {
        match client.receive() {
            Ok(_) => assert!(killed.elapsed() < Duration::from_secs(2), "still streaming"),
            Err(e) => break e,
        }
    };
    eprintln!("client error after the emulator went away: {err}");
    assert!(
        matches!(
            err,
            ClientError::Closed | ClientError::ClosedMidPackage { .. }
        ),
        "{err:?}"
    );
    assert!(matches!(
        RtdeClient::connect(addr, ClientConfig::default()),
        Err(ClientError::Connect { .. })
    ));

    // The controller comes back on the same address; a new client picks up.
    let again = support::start(EmulatorConfig {
        rtde: addr,
        ..support::config()
    });
    let mut client = connect(again.rtde_addr());
    client.setup_outputs(&STATE_OUTPUTS, 500.0).unwrap();
    client.start().unwrap();
    state(&mut client);
}

#[test]
fn a_silent_controller_is_a_read_timeout_not_a_hang() {
    let listener = TcpListener::bind((Ipv4Addr::LOCALHOST, 0)).unwrap();
    let addr = listener.local_addr().unwrap();
    let _silent = std::thread::spawn(move || {
        let (s, _) = listener.accept().unwrap();
        std::thread::sleep(Duration::from_secs(2));
        drop(s);
    });
    let t0 = Instant::now();
    let err = RtdeClient::connect(
        addr,
        ClientConfig {
            read_timeout: Duration::from_millis(200),
            ..ClientConfig::default()
        },
    )
    .unwrap_err();
    assert!(matches!(err, ClientError::Timeout { .. }), "{err:?}");
    assert!(t0.elapsed() < Duration::from_secs(1));
}

/// Forwards bytes between a client and `upstream`, one byte per write, each way.
fn one_byte_proxy(upstream: SocketAddr) -> SocketAddr {
    let listener = TcpListener::bind((Ipv4Addr::LOCALHOST, 0)).unwrap();
    let addr = listener.local_addr().unwrap();
    std::thread::spawn(move || {
        let (down, _) = listener.accept().unwrap();
        let up = TcpStream::connect(upstream).unwrap();
        for s in [&down, &up] {
            s.set_nodelay(true).unwrap();
        }
        let pump = |mut from: TcpStream, mut to: TcpStream| {
            std::thread::spawn(move || {
                let mut b = [0u8; 1];
                while let Ok(1) = from.read(&mut b) {
                    if to.write_all(&b).is_err() {
                        break;
                    }
                }
                let _ = to.shutdown(std::net::Shutdown::Both);
            })
        };
        pump(down.try_clone().unwrap(), up.try_clone().unwrap());
        pump(up, down);
    });
    addr
}

#[test]
fn the_client_survives_a_peer_that_delivers_one_byte_at_a_time() {
    let emulator = support::start(support::config());
    let proxy = one_byte_proxy(emulator.rtde_addr());
    let mut client = connect(proxy);
    assert_eq!(client.controller_version().unwrap().major, 5);
    client.setup_outputs(&STATE_OUTPUTS, 125.0).unwrap();
    let inputs = client.setup_inputs(&["input_double_register_31"]).unwrap();
    client.start().unwrap();
    client.send_inputs(&inputs, &[Value::Double(1.5)]).unwrap();
    let mut last = f64::NEG_INFINITY;
    for _ in 0..100 {
        let s = state(&mut client);
        assert!(s.timestamp > last);
        assert!(s.actual_q.iter().all(|x| x.is_finite()));
        last = s.timestamp;
    }
    client.pause().unwrap();
}

#[test]
fn a_malformed_package_gets_an_exception_message_and_the_connection_closes() {
    let emulator = support::start(support::config());
    let mut raw = TcpStream::connect(emulator.rtde_addr()).unwrap();
    raw.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    raw.write_all(&[0xff, 0xff, b'U']).unwrap();
    let mut reader = FrameReader::new(raw.try_clone().unwrap());
    let reply = ServerPackage::decode(reader.read_package().unwrap()).unwrap();
    let ServerPackage::TextMessage(t) = reply else {
        panic!("{reply:?}")
    };
    assert_eq!(t.level, WarningLevel::Exception);
    assert!(t.message.contains("over the maximum"), "{}", t.message);
    assert!(matches!(
        reader.read_package(),
        Err(robot_bridge::rtde::frame::FrameError::Closed)
    ));
}

#[test]
fn the_dashboard_answers_as_a_ur_dashboard_server_does() {
    let emulator = support::start(support::config());
    let mut d = Dashboard::connect(emulator.dashboard_addr());
    assert_eq!(d.greeting, "Connected: Universal Robots Dashboard Server");
    assert_eq!(d.command("robotmode"), "Robotmode: POWER_OFF");
    assert_eq!(d.command("play"), "Failed to execute: play");
    assert_eq!(d.command("power on"), "Powering on");
    assert_eq!(d.command("robotmode"), "Robotmode: IDLE");
    assert_eq!(d.command("brake release"), "Brake releasing");
    assert_eq!(d.command("robotmode"), "Robotmode: RUNNING");
    assert_eq!(d.command("programState"), "STOPPED <unnamed>");
    // Without the watchdog line: nothing writes the registers here.
    let unwatched: String = SERVO_PROGRAM
        .lines()
        .filter(|l| !l.contains("rtde_set_watchdog"))
        .map(|l| format!("{l}\n"))
        .collect();
    send_program(emulator.script_addr(), &unwatched);
    assert!(wait_for(Duration::from_secs(2), || emulator
        .status()
        .runtime
        == RuntimeState::Playing));
    assert_eq!(d.command("running"), "Program running: true");
    assert_eq!(d.command("stop"), "Stopped");
    assert_eq!(d.command("stop"), "Failed to execute: stop");
    assert_eq!(d.command("play"), "Starting program");
    assert_eq!(d.command("pause"), "Pausing program");
    assert_eq!(d.command("programState"), "PAUSED script");
    assert_eq!(d.command("hello"), "could not understand: 'hello'");
    assert_eq!(d.command("quit"), "Disconnected");
}

#[test]
fn a_program_sent_while_powered_off_waits_for_play() {
    let emulator = support::start(support::config());
    send_program(emulator.script_addr(), SERVO_PROGRAM);
    assert!(wait_for(Duration::from_secs(2), || emulator
        .status()
        .program_loaded));
    let status = emulator.status();
    assert_eq!(status.runtime, RuntimeState::Stopped);
    assert!(status.program_error.unwrap().contains("POWER_OFF"));
    power_up(&emulator);
    let mut d = Dashboard::connect(emulator.dashboard_addr());
    assert_eq!(d.command("play"), "Starting program");
}

#[test]
fn the_script_port_runs_only_servoj_programs_on_input_registers() {
    let p = parse_program(SERVO_PROGRAM).unwrap();
    assert_eq!(p.targets, [24, 25, 26, 27, 28, 29]);
    let w = p.watchdog.unwrap();
    assert_eq!(w.input, Input::Int(24));
    assert_eq!(w.frequency, 10.0);
    assert_eq!(w.action, WatchdogAction::Stop);
    // URScript's default watchdog action is "pause".
    let default_action = SERVO_PROGRAM.replace(", \"stop\")", ")");
    assert_eq!(
        parse_program(&default_action)
            .unwrap()
            .watchdog
            .unwrap()
            .action,
        WatchdogAction::Pause
    );
    assert_eq!(
        parse_program("def p():\n  movej([0,0,0,0,0,0])\nend\n"),
        Err(ProgramError::NoServoj)
    );
    assert_eq!(
        parse_program("def p():\n  servoj([read_input_float_register(1)])\nend\n"),
        Err(ProgramError::TooFewTargets { found: 1 })
    );
    assert!(matches!(
        parse_program(&SERVO_PROGRAM.replace("\"stop\"", "\"explode\"")),
        Err(ProgramError::BadWatchdog(_))
    ));
    // A commented-out servoj does not count.
    assert_eq!(
        parse_program("def p():\n  # servoj(q)\nend\n"),
        Err(ProgramError::NoServoj)
    );

    let emulator = support::start(support::config());
    send_program(
        emulator.script_addr(),
        "def p():\n  movej([0,0,0,0,0,0])\nend\n",
    );
    assert!(wait_for(Duration::from_secs(2), || emulator
        .status()
        .program_error
        .is_some()));
    assert!(!emulator.status().program_loaded);
}

#[test]
fn the_emulator_refuses_to_listen_beyond_loopback() {
    for ip in [
        Ipv4Addr::UNSPECIFIED,
        Ipv4Addr::new(10, 0, 0, 1),
        Ipv4Addr::new(192, 168, 1, 2),
    ] {
        let config = EmulatorConfig {
            dashboard: SocketAddr::from((ip, 0)),
            ..support::config()
        };
        // Validation alone refuses it, so a caller starting two controllers can check both
        // before either listens.
        assert!(
            matches!(config.validate(), Err(EmulatorError::NotLoopback { addr, .. }) if addr.ip() == ip)
        );
        let err = Emulator::start(config).unwrap_err();
        assert!(
            matches!(
                err,
                EmulatorError::NotLoopback {
                    server: "dashboard server",
                    ..
                }
            ),
            "{err}"
        );
    }
}

#[test]
fn actual_tcp_pose_is_the_configured_tool_centre_point() {
    let tool = Isometry3::from_parts(
        Translation3::new(0.01, -0.02, 0.1),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.3),
    );
    let emulator = support::start(EmulatorConfig {
        tcp: tool,
        ..support::config()
    });
    let mut client = connect(emulator.rtde_addr());
    client.setup_outputs(&STATE_OUTPUTS, 500.0).unwrap();
    client.start().unwrap();
    let s = state(&mut client);
    let ur_base = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
    );
    let pose = Ur5e::new(ur_base, tool).forward(&Joints::from_row_slice(&s.actual_q));
    let (p, r) = (pose.translation.vector, pose.rotation.scaled_axis());
    let expected = [p.x, p.y, p.z, r.x, r.y, r.z];
    for (got, want) in s.actual_tcp_pose.iter().zip(expected) {
        assert!(
            (got - want).abs() < 1e-9,
            "{:?} vs {expected:?}",
            s.actual_tcp_pose
        );
    }
}

#[test]
fn two_arms_run_side_by_side_on_their_own_loopback_addresses() {
    let left = [0.1, -1.2, 1.4, -1.8, -1.57, 0.0];
    let right = [-0.1, -1.9, -1.4, -1.3, 1.57, 0.3];
    let arms = [
        (Ipv4Addr::new(127, 0, 0, 2), left),
        (Ipv4Addr::new(127, 0, 0, 3), right),
    ]
    .map(|(ip, q)| {
        support::start(EmulatorConfig {
            initial_q: q,
            ..EmulatorConfig::on_loopback(ip)
        })
    });
    for (emulator, q) in arms.iter().zip([left, right]) {
        let mut client = connect(emulator.rtde_addr());
        client.setup_outputs(&STATE_OUTPUTS, 500.0).unwrap();
        client.start().unwrap();
        assert_eq!(state(&mut client).actual_q, q);
    }
    assert_ne!(arms[0].rtde_addr().ip(), arms[1].rtde_addr().ip());
}

#[test]
fn garbage_from_many_connections_never_takes_the_server_down() {
    use proptest::test_runner::{Config, TestRunner};
    let emulator = support::start(support::config());
    let addr = emulator.rtde_addr();
    let mut runner = TestRunner::new(Config::with_cases(64));
    let strategy = proptest::collection::vec(proptest::num::u8::ANY, 0..600);
    runner
        .run(&strategy, |bytes| {
            let mut s = TcpStream::connect(addr).unwrap();
            // A valid negotiation first, so the garbage reaches a session past its start.
            let mut b = Vec::new();
            ClientPackage::RequestProtocolVersion { version: 2 }
                .encode(&mut b)
                .unwrap();
            s.write_all(&b).unwrap();
            let _ = s.write_all(&bytes);
            Ok(())
        })
        .unwrap();
    // A text message from a client is accepted too.
    let mut client = connect(addr);
    client
        .send_text(robot_bridge::rtde::TextMessage {
            message: "hello".into(),
            source: "test".into(),
            level: WarningLevel::Info,
        })
        .unwrap();
    client.setup_outputs(&STATE_OUTPUTS, 500.0).unwrap();
    client.start().unwrap();
    state(&mut client);
}

#[test]
fn a_nan_joint_target_trips_a_protective_stop_and_never_reaches_the_arm() {
    let emulator = support::start(EmulatorConfig {
        start_running: true,
        ..support::config()
    });
    let mut client = connect(emulator.rtde_addr());
    let inputs = client.setup_inputs(&joint_target_inputs()).unwrap();
    client.start().unwrap();
    let mut target = emulator.status().q;
    target[4] = f64::NAN;
    client
        .send_inputs(&inputs, &joint_target_values(&target, 1))
        .unwrap();
    send_program(emulator.script_addr(), SERVO_PROGRAM);
    assert!(wait_for(Duration::from_secs(2), || emulator
        .status()
        .safety_mode
        == SafetyMode::ProtectiveStop));
    let status = emulator.status();
    assert!(status.stop_reason.unwrap().contains("joint 4 target NaN"));
    assert!(status.q.iter().all(|q| q.is_finite()));
}

#[test]
fn an_invalid_config_is_refused_before_anything_listens() {
    let mut nan_arm = support::config();
    nan_arm.arm.time_constant = 0.0;
    let mut elbow = support::config();
    elbow.initial_q[2] = 3.5;
    let mut noise = support::config();
    noise.force_noise[1] = -1.0;
    let mut tcp = support::config();
    tcp.tcp.translation.z = f64::NAN;
    for (config, field) in [
        (nan_arm, "arm.time_constant"),
        (elbow, "initial_q"),
        (noise, "force_noise"),
        (tcp, "tcp"),
    ] {
        match Emulator::start(config) {
            Err(EmulatorError::InvalidConfig { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{field}: {other:?}"),
        }
    }
}

#[test]
fn pause_stops_the_stream_recipes_change_only_while_paused_and_start_resumes() {
    let emulator = support::start(support::config());
    let mut client = RtdeClient::connect(
        emulator.rtde_addr(),
        ClientConfig {
            read_timeout: Duration::from_millis(200),
            ..ClientConfig::default()
        },
    )
    .unwrap();
    client.setup_outputs(&["timestamp"], 500.0).unwrap();
    client.start().unwrap();
    client.receive().unwrap();
    let err = client.setup_outputs(&["actual_q"], 500.0).unwrap_err();
    assert!(matches!(err, ClientError::RecipeRefused { .. }), "{err}");
    assert!(
        client
            .take_text_messages()
            .iter()
            .any(|t| t.message.contains("paused"))
    );
    client.pause().unwrap();
    assert!(matches!(client.receive(), Err(ClientError::Timeout { .. })));
    let recipe = client
        .setup_outputs(&["actual_q", "timestamp"], 125.0)
        .unwrap();
    client.start().unwrap();
    let p = client.receive().unwrap();
    assert_eq!(p.recipe_id, recipe.id());
    assert!(matches!(p.values[0], Value::Vector6d(_)));
}
