//! The systemd unit, a template of one instance per stream: `systemd-analyze verify` accepts
//! an instance of it (with ExecStart pointing at the binary just built), and the example
//! config is one `miketalk serve` takes.

use std::process::Command;

#[test]
fn systemd_analyze_accepts_the_unit() {
    let unit = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/systemd/miketalk@.service"
    ))
    .unwrap();
    assert!(
        unit.contains("--config /etc/miketalk/%i.toml"),
        "an instance is not configured by its own file"
    );
    assert!(
        unit.contains("Type=notify")
            && unit.contains("WatchdogSec=")
            && unit.contains("DynamicUser=yes")
    );
    for hardening in [
        "ProtectSystem=strict",
        "ProtectHome=yes",
        "PrivateTmp=yes",
        "NoNewPrivileges=yes",
        "RestrictAddressFamilies=",
    ] {
        assert!(unit.contains(hardening), "the unit lacks {hardening}");
    }
    let dir = tempfile::tempdir().unwrap();
    let local = unit.replace("/usr/local/bin/miketalk", env!("CARGO_BIN_EXE_miketalk"));
    std::fs::write(dir.path().join("miketalk@.service"), local).unwrap();
    // An instance, as `systemctl enable miketalk@face` makes it, from the template beside it.
    let instance = dir.path().join("miketalk@face.service");
    let out = Command::new("systemd-analyze")
        .args(["verify", instance.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    // Lines about the host's own units are not ours; any about miketalk's are.
    let ours: Vec<&str> = err.lines().filter(|l| l.contains("miketalk")).collect();
    assert!(
        out.status.success() && ours.is_empty(),
        "systemd-analyze: {err}"
    );
}

#[test]
fn the_example_config_is_accepted() {
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/systemd/miketalk.toml");
    let cli = miketalk::cli::parse(vec![
        "miketalk".into(),
        "serve".into(),
        "--config".into(),
        config.into(),
    ])
    .unwrap();
    let miketalk::cli::Command::Serve(args) = cli.command else {
        panic!("not serve");
    };
    assert_eq!(args.listen, "127.0.0.1:8731");
    assert_eq!(args.out.pipeline, "rtp");
    assert_eq!(args.out.port, 5004);
    let bad = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(bad.path(), "colour = \"blue\"\n").unwrap();
    let err = miketalk::cli::parse(vec![
        "miketalk".into(),
        "serve".into(),
        "--config".into(),
        bad.path().into(),
    ])
    .unwrap_err();
    assert_eq!(err.code, 2);
    assert!(
        err.message.contains("unknown field `colour`"),
        "{}",
        err.message
    );
}
