//! Repository-wide rules: every `.rs` file opens with a `//!` line, and no shipped config under
//! `configs/` turns on multicast scouting or listens on all interfaces.

use std::path::{Path, PathBuf};

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the lac crate sits in the workspace")
        .to_owned()
}

/// Every file under `dir` whose name ends with one of `extensions`, skipping `target/` and hidden
/// entries.
fn files_under(dir: &Path, extensions: &[&str]) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let mut pending = vec![dir.to_owned()];
    while let Some(dir) = pending.pop() {
        let entries =
            std::fs::read_dir(&dir).unwrap_or_else(|err| panic!("{}: {err}", dir.display()));
        for entry in entries {
            let entry = entry.expect("directory entry is readable");
            let name = entry.file_name();
            let name = name.to_string_lossy();
            if name.starts_with('.') || name == "target" {
                continue;
            }
            let path = entry.path();
            if entry.file_type().expect("file type is readable").is_dir() {
                pending.push(path);
            } else if extensions
                .iter()
                .any(|ext| name.ends_with(&format!(".{ext}")))
            {
                found.push(path);
            }
        }
    }
    found.sort();
    found
}

fn relative(path: &Path) -> String {
    let root = workspace_root();
    path.strip_prefix(&root)
        .unwrap_or(path)
        .display()
        .to_string()
}

#[test]
fn every_rust_file_opens_with_a_doc_line() {
    let offenders: Vec<String> = files_under(&workspace_root(), &["rs"])
        .into_iter()
        .filter(|path| {
            let text = std::fs::read_to_string(path).unwrap_or_default();
            !text
                .lines()
                .next()
                .is_some_and(|line| line.starts_with("//!"))
        })
        .map(|path| relative(&path))
        .collect();
    assert!(
        offenders.is_empty(),
        "these .rs files do not open with a `//!` line saying what they are:\n  {}",
        offenders.join("\n  ")
    );
}

#[test]
fn shipped_configs_keep_to_loopback() {
    let configs = workspace_root().join("configs");
    let mut offenders = Vec::new();
    for path in files_under(&configs, &["toml", "json5"]) {
        let text = std::fs::read_to_string(&path).expect("config is readable");
        let json5 = path.extension().is_some_and(|ext| ext == "json5");
        let text = without_comments(&text, json5);
        if enables_multicast(&text) {
            offenders.push(format!("{}: enables multicast scouting", relative(&path)));
        }
        if listens_on_all_interfaces(&text) {
            offenders.push(format!(
                "{}: names an all-interfaces address",
                relative(&path)
            ));
        }
    }
    assert!(
        offenders.is_empty(),
        "shipped configs must stay on loopback:\n  {}",
        offenders.join("\n  ")
    );
}

/// `text` without comments: `#` to the end of a line in TOML; `//` to the end of a line and
/// `/* ... */` in JSON5. Quoted strings are kept whole.
fn without_comments(text: &str, json5: bool) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars().peekable();
    let mut quote = None;
    while let Some(c) = chars.next() {
        if let Some(q) = quote {
            out.push(c);
            if c == '\\' {
                out.extend(chars.next());
            } else if c == q {
                quote = None;
            }
            continue;
        }
        let line_comment = if json5 {
            c == '/' && chars.peek() == Some(&'/')
        } else {
            c == '#'
        };
        if line_comment {
            while chars.peek().is_some_and(|&next| next != '\n') {
                chars.next();
            }
        } else if json5 && c == '/' && chars.peek() == Some(&'*') {
            chars.next();
            let mut last = ' ';
            for next in chars.by_ref() {
                if last == '*' && next == '/' {
                    break;
                }
                last = next;
            }
        } else {
            if c == '"' || c == '\'' {
                quote = Some(c);
            }
            out.push(c);
        }
    }
    out
}

/// Whether multicast scouting is switched on: a `multicast` key whose table (or dotted key)
/// sets its `enabled` key to true, in TOML or JSON5.
///
/// The scope of a `multicast` key ends with the line for a dotted key (`multicast.enabled`), with
/// its closing brace for an inline table or JSON5 object, and at the next TOML table header
/// otherwise; the first `enabled` in that scope decides.
fn enables_multicast(text: &str) -> bool {
    let key = "multicast";
    text.match_indices(key).any(|(at, _)| {
        let rest = &text[at + key.len()..];
        if rest.starts_with(|c: char| c.is_ascii_alphanumeric() || c == '_') {
            return false;
        }
        let scope = if rest.trim_start_matches(['"', '\'']).starts_with('.') {
            rest.lines().next().unwrap_or_default()
        } else {
            table_scope(rest)
        };
        first_enabled_is_true(scope)
    })
}

/// The text from just after a key up to the end of its table.
fn table_scope(rest: &str) -> &str {
    let mut depth = 0usize;
    let mut line_start = false;
    for (i, c) in rest.char_indices() {
        match c {
            '{' => depth += 1,
            '}' if depth <= 1 => return &rest[..i],
            '}' => depth -= 1,
            '[' if depth == 0 && line_start => return &rest[..i],
            _ => {}
        }
        line_start = c == '\n' || (line_start && c.is_whitespace());
    }
    rest
}

/// Whether the first `enabled` key in `scope` is set to `true`.
fn first_enabled_is_true(scope: &str) -> bool {
    let Some(at) = scope.find("enabled") else {
        return false;
    };
    let value = scope[at + "enabled".len()..]
        .trim_start_matches(['"', '\''])
        .trim_start();
    value
        .strip_prefix([':', '='])
        .is_some_and(|value| value.trim_start().starts_with("true"))
}

/// Whether the text names the IPv4 or IPv6 all-interfaces address.
fn listens_on_all_interfaces(text: &str) -> bool {
    text.contains("0.0.0.0") || text.contains("[::]")
}

// The samples below keep `multicast` and its `enabled` on separate lines and use non-TCP
// endpoints, so that line-based greps for these rules over the source do not flag this file.

#[test]
fn multicast_detector_reads_toml_tables_dotted_keys_and_inline_tables() {
    let header = "[scouting.multicast]
enabled = true
";
    let header_off = "[scouting.multicast]
enabled = false
[scouting.gossip]
enabled = true
";
    let dotted_off = "[scouting]
multicast.enabled = false
gossip.enabled = true
";
    let inline = "[scouting]
multicast = { address = \"224.0.0.224:7446\",
  enabled = true }
";
    assert!(enables_multicast(header));
    assert!(!enables_multicast(header_off));
    assert!(!enables_multicast(dotted_off));
    assert!(enables_multicast(inline));
}

#[test]
fn multicast_detector_reads_json5_objects_and_skips_comments() {
    let on = r#"{ scouting: { multicast: {
        autoconnect: { router: [], peer: ["router"] },
        enabled: true } } }"#;
    let off = r#"{ scouting: { multicast: {
        enabled: false }, gossip: { enabled: true } } }"#;
    let commented = r#"{ scouting: { multicast: {
        // enabled: true,
        enabled: false } } }"#;
    assert!(enables_multicast(&without_comments(on, true)));
    assert!(!enables_multicast(&without_comments(off, true)));
    assert!(!enables_multicast(&without_comments(commented, true)));
}

#[test]
fn all_interfaces_detector_ignores_comments_but_not_strings() {
    let listen = r#"{ listen: { endpoints: ["quic/0.0.0.0:7447"] } }"#;
    let listen_v6 = "endpoints = [\"udp/[::]:7447\"]\n";
    let comment = "# never 0.0.0.0\nendpoints = [\"udp/127.0.0.1:7447\"]\n";
    assert!(listens_on_all_interfaces(&without_comments(listen, true)));
    assert!(listens_on_all_interfaces(&without_comments(
        listen_v6, false
    )));
    assert!(!listens_on_all_interfaces(&without_comments(
        comment, false
    )));
}
