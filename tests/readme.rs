//! README.md opens with the two commands a new user runs; CI must run exactly the second one.

use std::fs;

fn commands() -> Vec<String> {
    let readme = fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
    let block = readme
        .split("```sh\n")
        .nth(1)
        .expect("README opens with a sh block");
    block
        .split("```")
        .next()
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect()
}

#[test]
fn ci_runs_the_readme_test_command() {
    let cmds = commands();
    assert_eq!(cmds.len(), 2, "two commands: {cmds:?}");
    assert!(
        cmds[0].contains("apt-get install -y petsc-dev libclang-dev pkg-config")
            && cmds[0].ends_with("cargo run --release -- run")
    );
    let ci = fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/.ci/run")).unwrap();
    let last = ci.lines().rev().find(|l| !l.trim().is_empty()).unwrap();
    assert_eq!(
        last.trim(),
        cmds[1].trim(),
        ".ci/run must end with the README's test command"
    );
}

/// Splits a command line as a POSIX shell would for the quoting the docs use ('...' and "...").
fn words(line: &str) -> Vec<String> {
    let (mut out, mut word, mut quote, mut any) = (Vec::new(), String::new(), None, false);
    for c in line.chars() {
        match (quote, c) {
            (None, '\'' | '"') => (quote, any) = (Some(c), true),
            (Some(q), c) if c == q => quote = None,
            (None, c) if c.is_whitespace() => {
                if any {
                    out.push(std::mem::take(&mut word));
                }
                any = false;
            }
            (_, c) => (word, any) = (word + &c.to_string(), true),
        }
    }
    if any {
        out.push(word);
    }
    out
}

/// The softbed commands written out in README.md and docs/guide/: the lines of its sh blocks and
/// its inline code, each as softbed's arguments (a launcher or `cargo run --release --` in front
/// taken off). A form with a placeholder (an upper-case word such as DIR or FILE, `[...]`,
/// `a | b`, `...`) and a command named without its arguments (`softbed plot`) are not commands.
fn documented_commands() -> Vec<(String, Vec<String>)> {
    let root = env!("CARGO_MANIFEST_DIR");
    let mut files = vec![format!("{root}/README.md")];
    let guide = std::path::Path::new(root).join("docs/guide");
    for e in fs::read_dir(&guide).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "md") {
            files.push(p.display().to_string());
        }
    }
    files.sort();
    let mut out = Vec::new();
    for f in files {
        let text = fs::read_to_string(&f).unwrap();
        let mut spans = Vec::new();
        // Fenced blocks: one command per line, a trailing comment off.
        let mut prose = String::new();
        for (k, part) in text.split("```").enumerate() {
            if k % 2 == 1 {
                for l in part.lines().skip(1) {
                    spans.push(l.split(" # ").next().unwrap().trim().to_string());
                }
            } else {
                prose.push_str(part);
            }
        }
        // Inline code, which Markdown lets run over a line break.
        let flat = prose.replace('\n', " ");
        spans.extend(
            flat.split('`')
                .skip(1)
                .step_by(2)
                .map(|s| s.trim().to_string()),
        );
        for s in spans {
            let mut w = words(&s);
            if w.first().is_some_and(|x| x == "mpiexec") {
                w.drain(..3.min(w.len()));
            }
            if w.len() >= 3 && w[..3] == ["cargo", "run", "--release"] {
                w.drain(..3);
                w[0] = "softbed".into();
            }
            if w.first().is_none_or(|x| x != "softbed") || w.len() < 2 {
                continue;
            }
            let placeholder = |x: &String| {
                x.contains(['[', ']', '|'])
                    || x.contains("...")
                    || (x.len() >= 3 && x.chars().all(|c| c.is_ascii_uppercase() || c == '_'))
            };
            let named_only = w.len() == 2 && ["analyze", "plot", "sweep"].contains(&w[1].as_str());
            if w.iter().any(placeholder) || named_only || w.last().is_some_and(|x| x == "--report")
            {
                continue;
            }
            // A command written with --check already is run as written.
            let args = w[1..].iter().filter(|x| *x != "--check").cloned().collect();
            out.push((f.clone(), args));
        }
    }
    out
}

#[test]
fn every_command_in_the_readme_and_the_guide_is_accepted() {
    let cmds = documented_commands();
    assert!(cmds.len() >= 20, "{} commands found", cmds.len());
    let root = env!("CARGO_MANIFEST_DIR");
    let mut failed = Vec::new();
    for (file, args) in &cmds {
        // A command on a run folder refers to one of the user's; the docs' own are made here.
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_softbed"))
            .arg("--check")
            .args(args)
            .current_dir(root)
            .output()
            .unwrap();
        eprintln!("{file}: softbed --check {}", args.join(" "));
        if !o.status.success() {
            failed.push(format!(
                "{file}: softbed {}: {}",
                args.join(" "),
                String::from_utf8_lossy(&o.stderr).trim()
            ));
        }
    }
    assert!(failed.is_empty(), "{}", failed.join("\n"));
}
