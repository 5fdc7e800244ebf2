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
