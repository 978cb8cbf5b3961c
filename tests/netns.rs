//! Several machines simulated with Linux network namespaces: the learner in one namespace, two
//! actors in two others, joined by veth pairs and a bridge inside the learner's namespace, train
//! together over Zenoh TCP. Needs root (or CAP_SYS_ADMIN and CAP_NET_ADMIN) and iproute2; where
//! namespaces cannot be created the test fails saying why, it never passes or skips.
//!
//! Nothing is configured in the root namespace: every link is created inside a namespace of the
//! test's, and deleting the namespaces (the guard does, however the test ends) removes them.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

const RUN: &str = "netns-test";
/// The learner's router port, on the learner namespace's bridge address.
const PORT: u16 = 7447;
/// Inserted transitions at which the learner stops the run.
const STEPS: u64 = 1500;
const WARMUP: u64 = 300;
/// Namespace name prefixes; a name is `<prefix><pid of the test process>`.
const LEARNER_NS: &str = "lacl-";
const ACTOR_NS: [&str; 2] = ["laca1-", "laca2-"];
/// The bridge in the learner namespace and its ports (the learner ends of the veth pairs).
const BRIDGE: &str = "lac-br";
const LEARNER_PORTS: [&str; 2] = ["lac-a1", "lac-a2"];
/// The actor end of each veth pair, inside the actor's namespace.
const ACTOR_LINK: &str = "lac0";
/// What the test needs of the machine, said when it is missing.
const NEEDS: &str = "this test needs root (or CAP_SYS_ADMIN and CAP_NET_ADMIN), iproute2's `ip` \
                     and the veth and bridge kernel modules; it fails rather than skip without";

fn lac() -> &'static str {
    env!("CARGO_BIN_EXE_lac")
}

/// The tiny-network config of `tests/distributed.rs`, with this test's run name.
fn setup(dir: &Path) -> PathBuf {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/lac.toml");
    let config = dir.join("tiny.toml");
    std::fs::write(
        &config,
        format!(
            "extends = {:?}\n[run]\nname = \"{RUN}\"\n[sac]\nwarmup_steps = {WARMUP}\n\
             critic_burn_in = 0\nactor_hidden = [32, 32]\ncritic_hidden = [32, 32]\n\
             batch_size = 32\nreplay_capacity = 50000\n",
            shipped.display().to_string()
        ),
    )
    .expect("config");
    config
}

/// `ip ARGS`: its stdout, or why it failed.
fn ip(args: &[&str]) -> Result<String, String> {
    let out = Command::new("ip")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .map_err(|err| format!("cannot run `ip` (iproute2): {err}"))?;
    if out.status.success() {
        Ok(String::from_utf8_lossy(&out.stdout).into_owned())
    } else {
        Err(format!(
            "`ip {}` failed ({}): {}",
            args.join(" "),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// `ip netns exec NS PROGRAM` (which execs PROGRAM inside NS: the child is PROGRAM itself).
fn exec_in(ns: &str, program: &str) -> Command {
    let mut cmd = Command::new("ip");
    cmd.args(["netns", "exec", ns, program])
        .stdin(Stdio::null());
    cmd
}

/// Runs `cmd` to its end within `limit` (killing it otherwise): status, stdout, stderr.
fn run_within(mut cmd: Command, limit: Duration) -> Option<(ExitStatus, String, String)> {
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .ok()?;
    let deadline = Instant::now() + limit;
    while Instant::now() < deadline {
        if let Ok(Some(_)) = child.try_wait() {
            let out = child.wait_with_output().ok()?;
            return Some((
                out.status,
                String::from_utf8_lossy(&out.stdout).into_owned(),
                String::from_utf8_lossy(&out.stderr).into_owned(),
            ));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
    None
}

/// `ss ARGS` inside `ns`: its lines.
fn ss(ns: &str, args: &[&str]) -> Vec<String> {
    let mut cmd = exec_in(ns, "ss");
    cmd.args(args);
    match run_within(cmd, Duration::from_secs(10)) {
        Some((status, out, _)) if status.success() => out.lines().map(str::to_owned).collect(),
        other => panic!("`ss {}` in {ns} failed: {other:?}", args.join(" ")),
    }
}

fn on_path(program: &str) -> bool {
    std::env::var_os("PATH")
        .is_some_and(|path| std::env::split_paths(&path).any(|dir| dir.join(program).is_file()))
}

/// The test process id in a namespace name of this test's scheme.
fn owner(name: &str) -> Option<u32> {
    std::iter::once(LEARNER_NS)
        .chain(ACTOR_NS)
        .find_map(|prefix| name.strip_prefix(prefix)?.parse().ok())
}

fn namespaces() -> Vec<String> {
    ip(&["netns", "list"])
        .unwrap_or_default()
        .lines()
        .filter_map(|line| line.split_whitespace().next())
        .map(str::to_owned)
        .collect()
}

/// SIGKILLs whatever still runs inside `ns` (a namespace of this test's), then deletes it.
fn remove_namespace(ns: &str) {
    for pid in ip(&["netns", "pids", ns])
        .unwrap_or_default()
        .split_whitespace()
    {
        if let Ok(pid) = pid.parse::<i32>() {
            let pid = nix::unistd::Pid::from_raw(pid);
            let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGKILL);
        }
    }
    let _ = ip(&["netns", "del", ns]);
}

/// Removes namespaces of this scheme left by an earlier run whose test process is gone.
fn remove_stale() {
    let me = std::process::id();
    for name in namespaces() {
        if let Some(pid) = owner(&name)
            && (pid == me || !Path::new(&format!("/proc/{pid}")).exists())
        {
            eprintln!("removing the stale namespace {name}");
            remove_namespace(&name);
        }
    }
}

/// Interface names in the root namespace (the test's own).
fn root_links() -> Vec<String> {
    ip(&["-o", "link", "show"])
        .unwrap_or_else(|err| panic!("{NEEDS}: {err}"))
        .lines()
        .filter_map(|line| line.split(':').nth(1))
        .map(|name| name.trim().split('@').next().unwrap_or("").to_owned())
        .collect()
}

/// A process started inside a namespace, its stderr in a log file.
struct Proc {
    name: String,
    child: Child,
    log: PathBuf,
    status: Option<ExitStatus>,
}

impl Proc {
    /// The last lines of its log.
    fn log_tail(&self) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        let start = lines.len().saturating_sub(30);
        format!(
            "--- {} ({}), last lines:\n{}",
            self.name,
            self.log.display(),
            lines[start..].join("\n")
        )
    }

    /// Its exit status, once it has exited.
    fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = self.child.try_wait().expect("try_wait");
        }
        self.status
    }

    fn stdout(&mut self) -> String {
        let mut out = String::new();
        if let Some(mut s) = self.child.stdout.take() {
            std::io::Read::read_to_string(&mut s, &mut out).expect("stdout");
        }
        out
    }
}

/// Three namespaces (learner, two actors) and the processes in them; dropping it kills the
/// processes and deletes the namespaces, which deletes their links.
struct Net {
    learner_ns: String,
    actor_ns: [String; 2],
    /// `10.213.<subnet>.0/24`, used only inside the namespaces.
    subnet: u8,
    procs: Vec<Proc>,
    dir: PathBuf,
}

impl Drop for Net {
    fn drop(&mut self) {
        for p in &mut self.procs {
            if p.poll().is_none() {
                let _ = p.child.kill();
                let _ = p.child.wait();
            }
        }
        for ns in std::iter::once(&self.learner_ns).chain(&self.actor_ns) {
            remove_namespace(ns);
        }
    }
}

impl Net {
    /// Makes the namespaces and links, or panics saying why they cannot be made.
    fn create(dir: &Path) -> Net {
        let pid = std::process::id();
        remove_stale();
        let mut net = Net {
            learner_ns: format!("{LEARNER_NS}{pid}"),
            actor_ns: ACTOR_NS.map(|prefix| format!("{prefix}{pid}")),
            subnet: (pid % 250 + 1) as u8,
            procs: Vec::new(),
            dir: dir.to_owned(),
        };
        if let Err(err) = net.build() {
            panic!("cannot create the network namespaces: {NEEDS}: {err}");
        }
        net
    }

    fn learner_addr(&self) -> String {
        format!("10.213.{}.1", self.subnet)
    }

    fn actor_addr(&self, k: usize) -> String {
        format!("10.213.{}.{}", self.subnet, k + 2)
    }

    fn endpoint(&self) -> String {
        format!("tcp/{}:{PORT}", self.learner_addr())
    }

    fn build(&mut self) -> Result<(), String> {
        let l = self.learner_ns.clone();
        // The guard deletes whatever was made, even if a later step fails.
        ip(&["netns", "add", &l])?;
        for a in self.actor_ns.clone() {
            ip(&["netns", "add", &a])?;
        }
        ip(&["-n", &l, "link", "add", BRIDGE, "type", "bridge"])?;
        let bridge_addr = format!("{}/24", self.learner_addr());
        ip(&["-n", &l, "addr", "add", &bridge_addr, "dev", BRIDGE])?;
        for (k, a) in self.actor_ns.clone().iter().enumerate() {
            // Made inside the actor namespace, its peer put straight into the learner's.
            ip(&[
                "-n",
                a,
                "link",
                "add",
                ACTOR_LINK,
                "type",
                "veth",
                "peer",
                "name",
                LEARNER_PORTS[k],
                "netns",
                &l,
            ])?;
            ip(&["-n", &l, "link", "set", LEARNER_PORTS[k], "master", BRIDGE])?;
            let addr = format!("{}/24", self.actor_addr(k));
            ip(&["-n", a, "addr", "add", &addr, "dev", ACTOR_LINK])?;
            ip(&["-n", a, "link", "set", "lo", "up"])?;
            ip(&["-n", a, "link", "set", ACTOR_LINK, "up"])?;
            ip(&["-n", &l, "link", "set", LEARNER_PORTS[k], "up"])?;
        }
        ip(&["-n", &l, "link", "set", "lo", "up"])?;
        ip(&["-n", &l, "link", "set", BRIDGE, "up"])?;
        Ok(())
    }

    /// One attempt to reach the learner's address from actor namespace `k`: `ping` where it is
    /// installed, otherwise a TCP connect to the router port, for which a refusal (nothing
    /// listens yet) proves the address answers as well as a connection does.
    fn reach(&self, k: usize) -> Result<(), String> {
        let ns = &self.actor_ns[k];
        let target = self.learner_addr();
        let (cmd, tcp) = if on_path("ping") {
            let mut cmd = exec_in(ns, "ping");
            cmd.args(["-c1", "-W1", &target]);
            (cmd, false)
        } else {
            let mut cmd = exec_in(ns, "bash");
            cmd.args(["-c", &format!("exec 3<>/dev/tcp/{target}/{PORT}")]);
            (cmd, true)
        };
        match run_within(cmd, Duration::from_secs(5)) {
            Some((status, _, _)) if status.success() => Ok(()),
            Some((_, _, err)) if tcp && err.contains("refused") => Ok(()),
            Some((status, out, err)) => Err(format!("{status}: {out}{err}")),
            None => Err("no answer within 5 s".to_owned()),
        }
    }

    /// Waits until both actor namespaces reach the learner's.
    fn check_connectivity(&self) {
        if !on_path("ping") {
            eprintln!("no `ping` installed: checking reachability with a TCP connect instead");
        }
        for k in 0..2 {
            let deadline = Instant::now() + Duration::from_secs(20);
            loop {
                match self.reach(k) {
                    Ok(()) => break,
                    Err(err) if Instant::now() >= deadline => panic!(
                        "{} cannot reach {} in {} within 20 s: {err}",
                        self.actor_ns[k],
                        self.learner_addr(),
                        self.learner_ns
                    ),
                    Err(_) => std::thread::sleep(Duration::from_millis(100)),
                }
            }
        }
    }

    /// Starts `lac ARGS` inside `ns`.
    fn spawn(&mut self, name: &str, ns: &str, args: &[String]) {
        let log = self.dir.join(format!("{name}.log"));
        let mut cmd = exec_in(ns, lac());
        cmd.args(args)
            .stdout(Stdio::piped())
            .stderr(File::create(&log).expect("log file"));
        let child = cmd
            .spawn()
            .unwrap_or_else(|err| panic!("{name} does not start: {err}"));
        self.procs.push(Proc {
            name: name.to_owned(),
            child,
            log,
            status: None,
        });
    }

    fn logs(&self) -> String {
        self.procs
            .iter()
            .map(Proc::log_tail)
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// Panics, with every log, if a process has already exited with a failure.
    fn no_failure(&mut self, doing: &str) {
        let mut failed = Vec::new();
        for p in &mut self.procs {
            if let Some(status) = p.poll()
                && !status.success()
            {
                failed.push(format!("{} exited with {status}", p.name));
            }
        }
        if !failed.is_empty() {
            panic!("{}: {doing}\n{}", failed.join("; "), self.logs());
        }
    }

    /// Polls `ok` (checking no process has failed) until it holds or `limit` passes.
    fn until(&mut self, limit: Duration, what: &str, mut ok: impl FnMut(&mut Net) -> bool) {
        let deadline = Instant::now() + limit;
        loop {
            if ok(self) {
                return;
            }
            self.no_failure(&format!("waiting for {what}"));
            if Instant::now() >= deadline {
                panic!("not {what} within {limit:?}\n{}", self.logs());
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Bytes received and sent by a learner-side veth end: what crossed between the learner's
    /// namespace and actor `k`'s.
    fn veth_bytes(&self, k: usize) -> (u64, u64) {
        let json = ip(&[
            "-n",
            &self.learner_ns,
            "-j",
            "-s",
            "link",
            "show",
            LEARNER_PORTS[k],
        ])
        .expect("link statistics");
        let v: serde_json::Value = serde_json::from_str(&json).expect("ip -j output");
        let stats = &v[0]["stats64"];
        (
            stats["rx"]["bytes"].as_u64().expect("rx bytes"),
            stats["tx"]["bytes"].as_u64().expect("tx bytes"),
        )
    }
}

fn json_lines(out: &str) -> Vec<serde_json::Value> {
    out.lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// The local (or, with `peer`, the remote) address column of `ss -Hn` lines in `state`.
fn addresses(lines: &[String], state: &str, peer: bool) -> Vec<String> {
    lines
        .iter()
        .filter_map(|line| {
            let cols: Vec<&str> = line.split_whitespace().collect();
            if cols.first() != Some(&state) {
                return None;
            }
            cols.get(if peer { 4 } else { 3 })
                .map(|addr| addr.to_string())
        })
        .collect()
}

#[test]
fn learner_and_two_actors_train_across_network_namespaces() {
    let started = Instant::now();
    let dir = std::env::temp_dir().join(format!("lac-netns-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    let config = setup(&dir);
    let zenoh = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/zenoh/multi-machine.json5");
    let root_before = root_links();

    let mut net = Net::create(&dir);
    let names: Vec<String> = std::iter::once(net.learner_ns.clone())
        .chain(net.actor_ns.clone())
        .collect();
    assert_eq!(
        root_links(),
        root_before,
        "the root namespace's interfaces changed"
    );
    assert!(
        !root_before.iter().any(|name| name.starts_with("lac")),
        "a lac link in the root namespace: {root_before:?}"
    );
    net.check_connectivity();

    // The learner: router on its namespace's bridge address, and nowhere else.
    let common = |sub: &str| -> Vec<String> {
        vec![
            // Info logs (Zenoh's links included) go to the log files shown on a failure.
            "-v".into(),
            "--config".into(),
            config.display().to_string(),
            sub.into(),
            "--zenoh-config".into(),
            zenoh.display().to_string(),
        ]
    };
    let mut args = common("learner");
    args.extend(
        [
            "--listen",
            &net.endpoint(),
            "--out",
            &dir.join("run").display().to_string(),
            "--steps",
            &STEPS.to_string(),
            "--eval-every",
            "0",
            "--weights-every",
            "20",
        ]
        .map(String::from),
    );
    let learner_ns = net.learner_ns.clone();
    net.spawn("learner", &learner_ns, &args);
    let listen = format!("{}:{PORT}", net.learner_addr());
    net.until(Duration::from_secs(60), "the learner listening", |net| {
        addresses(&ss(&net.learner_ns, &["-Htln"]), "LISTEN", false) == [listen.clone()]
    });

    for k in 0..2 {
        let mut args = common("actor");
        args.extend(["--id", &(k + 1).to_string(), "--connect", &net.endpoint()].map(String::from));
        let ns = net.actor_ns[k].clone();
        net.spawn(&format!("actor {}", k + 1), &ns, &args);
    }
    // Both actors' sessions reach the router from their own namespaces' addresses.
    net.until(
        Duration::from_secs(60),
        "both actors connected to the learner",
        |net| {
            let peers = addresses(&ss(&net.learner_ns, &["-Htn"]), "ESTAB", true);
            (0..2).all(|k| {
                let from = format!("{}:", net.actor_addr(k));
                peers.iter().any(|p| p.starts_with(&from))
            })
        },
    );
    // No UDP socket anywhere: multicast scouting (UDP 7446) is off in every process.
    for ns in &names {
        let udp = ss(ns, &["-Huan"]);
        assert!(udp.is_empty(), "UDP sockets in {ns}: {udp:?}");
    }

    // The learner ends the run at STEPS inserted transitions and tells the actors to stop.
    let limit = Duration::from_secs(180);
    net.until(limit, "all three processes exited", |net| {
        net.procs.iter_mut().all(|p| p.poll().is_some())
    });
    net.no_failure("the run ended");
    let crossed: Vec<(u64, u64)> = (0..2).map(|k| net.veth_bytes(k)).collect();
    let outs: Vec<(String, String)> = net
        .procs
        .iter_mut()
        .map(|p| (p.name.clone(), p.stdout()))
        .collect();
    let logs = net.logs();
    drop(net);
    let left: Vec<String> = namespaces()
        .into_iter()
        .filter(|ns| names.contains(ns))
        .collect();
    assert!(left.is_empty(), "namespaces not removed: {left:?}");

    let (_, learner_out) = &outs[0];
    let summary = json_lines(learner_out)
        .into_iter()
        .find(|v| v.get("updates").is_some())
        .unwrap_or_else(|| panic!("no learner summary in {learner_out:?}\n{logs}"));
    let inserted = summary["env_steps"].as_u64().expect("env_steps");
    let updates = summary["updates"].as_u64().expect("updates");
    assert!(inserted >= STEPS, "{summary}");
    assert_eq!(
        updates,
        inserted - WARMUP,
        "one update per transition after warm-up: {summary}"
    );
    assert!(
        summary["weights_version"].as_u64().unwrap_or(0) > 0,
        "{summary}"
    );
    assert_eq!(summary["dropped"], serde_json::json!({}), "{summary}");
    for (k, (name, out)) in outs[1..].iter().enumerate() {
        let a = json_lines(out)
            .into_iter()
            .find(|v| v.get("actor").is_some())
            .unwrap_or_else(|| panic!("no summary from {name} in {out:?}\n{logs}"));
        assert_eq!(a["actor"].as_u64(), Some(k as u64 + 1), "{a}");
        assert!(a["episodes"].as_u64().unwrap_or(0) > 0, "{name}: {a}");
        assert!(
            a["policy_version"].as_u64().unwrap_or(0) > 0,
            "{name} never got weights: {a}"
        );
        assert_eq!(a["rejected_weights"].as_u64(), Some(0), "{name}: {a}");
        // Transitions went to the learner and weights came back over this actor's veth pair.
        let (from_actor, to_actor) = crossed[k];
        assert!(
            from_actor > 100_000 && to_actor > 10_000,
            "{name}'s veth carried {from_actor} B in and {to_actor} B out"
        );
    }
    eprintln!(
        "trained across namespaces in {:.1} s; veth bytes (in, out): {crossed:?}",
        started.elapsed().as_secs_f64()
    );
    assert_eq!(
        root_links(),
        root_before,
        "the root namespace's interfaces changed"
    );
    std::fs::remove_dir_all(&dir).expect("clean up");
}
