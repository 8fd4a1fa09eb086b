//! The `seabo` binary's exit codes and messages. (Also makes `cargo test` build the binary
//! that tests/test_cli*.py drive.)

use std::process::Command;

fn seabo() -> Command {
    Command::new(env!("CARGO_BIN_EXE_seabo"))
}

#[test]
fn help_lists_the_subcommands() {
    let out = seabo().arg("--help").output().unwrap();
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    for c in ["annotate", "convert", "info"] {
        assert!(s.contains(c), "{s}");
    }
}

#[test]
fn usage_errors_exit_2_and_data_errors_exit_1() {
    let out = seabo().args(["annotate", "x"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "missing --out is a usage error");
    let dir = std::env::temp_dir().join(format!("seabo-cli-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = seabo().env("MINARI_DATASETS_PATH", &dir).args(["info", "ns/missing-v0"]).output().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("not found") && err.contains("missing-v0"), "{err}");
}
