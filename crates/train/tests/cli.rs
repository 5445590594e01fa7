//! The `train` binary's command line: `--help` lists the shipped configs, and a bare config name
//! resolves to `configs/<name>`.

use std::path::PathBuf;
use std::process::Command;

/// The workspace root of this checkout (read at run time, see `config.rs` tests).
fn workspace() -> PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")))
        .join("../..")
}

fn train() -> Command {
    Command::new(env!("CARGO_BIN_EXE_train"))
}

#[test]
fn help_lists_the_shipped_configs() {
    let out = train()
        .arg("--help")
        .current_dir(workspace())
        .output()
        .unwrap();
    assert!(out.status.success());
    let help = String::from_utf8(out.stdout).unwrap();
    assert!(help.contains("duet_obvln.toml"), "{help}");
    assert!(help.contains("demo.toml"), "{help}");
    // with the first comment line of each
    assert!(help.contains("DUET \"+ObVLN\" (paper Table 2)"), "{help}");
}

#[test]
fn a_bare_config_name_resolves_to_configs() {
    let tmp = tempfile::tempdir().unwrap();
    // `--config demo` is configs/demo.toml, from the workspace root (./configs) and from
    // elsewhere (the configs/ of the workspace the binary was built in); the invalid run-name
    // override stops the run right after the config is read
    for cwd in [workspace(), tmp.path().to_path_buf()] {
        let out = train()
            .args(["--config", "demo", "--name", "zz/bogus"])
            .current_dir(&cwd)
            .output()
            .unwrap();
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("configs/demo.toml: key `name`") && err.contains("zz/bogus"),
            "from {}: {err}",
            cwd.display()
        );
    }
    // an unknown name lists the tried paths and the shipped configs
    let out = train()
        .args(["--config", "zz_no_such_config"])
        .current_dir(tmp.path())
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    for want in [
        "zz_no_such_config: not found",
        "configs/zz_no_such_config.toml",
        "duet_obvln.toml",
    ] {
        assert!(err.contains(want), "{want} not in {err}");
    }
}
