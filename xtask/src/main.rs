//! `cargo xtask test [NEXTEST ARGS...]`: installs what the tests need beyond
//! the Rust toolchain, then runs `cargo nextest run --workspace`.
//!
//! - the independent MCAP reader's Python packages, in a virtual environment
//!   under `target/xtask/venv` (never the system Python, which Debian marks
//!   as externally managed), reinstalled only when its requirements change;
//! - Debian's chromium for the live view's browser test, when it is missing
//!   (through sudo when not root);
//! - the independent Foxglove client's npm packages (`npm ci` in
//!   `tests/foxglove-client`, from its lockfile; again when it changes), and
//!   Debian's Node.js and npm first when they are missing;
//! - iproute2's `ip` for the bridge's network-namespace test, when it is
//!   missing;
//! - cargo-nextest, when it is missing.
//!
//! Each step says what it does; a step that cannot be done stops with the
//! command a person would run instead.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};

const REQUIREMENTS: &str = "recording/tests/requirements.txt";
const FOXGLOVE_CLIENT: &str = "tests/foxglove-client";
const DEFAULT_CHROMIUM: &str = "/usr/bin/chromium";

fn main() -> ExitCode {
    let mut args = std::env::args_os().skip(1);
    match args.next().as_deref().and_then(|a| a.to_str()) {
        Some("test") => match test(args.collect()) {
            Ok(code) => code,
            Err(e) => {
                eprintln!("xtask: {e}");
                ExitCode::FAILURE
            }
        },
        Some("setup") => match setup() {
            Ok(_) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("xtask: {e}");
                ExitCode::FAILURE
            }
        },
        _ => {
            eprintln!(
                "usage: cargo xtask test [NEXTEST ARGS...]   set up, then run the tests\n       \
                 cargo xtask setup                      only set up"
            );
            ExitCode::from(2)
        }
    }
}

/// What the tests are told about the tools set up for them.
struct Tools {
    python: PathBuf,
    chromium: PathBuf,
    /// The directory of the Foxglove client script, its packages installed.
    foxglove_client: PathBuf,
}

fn test(nextest_args: Vec<OsString>) -> Result<ExitCode, String> {
    let tools = setup()?;
    let status = Command::new(cargo())
        .args([
            "nextest",
            "run",
            "--workspace",
            "--locked",
            "--no-fail-fast",
        ])
        .args(nextest_args)
        .env("SWARM_PYTHON", &tools.python)
        .env("SWARM_CHROMIUM", &tools.chromium)
        .env("SWARM_FOXGLOVE_CLIENT", &tools.foxglove_client)
        .status()
        .map_err(|e| format!("cannot run cargo nextest: {e}"))?;
    Ok(match status.code() {
        Some(0) => ExitCode::SUCCESS,
        Some(code) => ExitCode::from(u8::try_from(code).unwrap_or(1)),
        None => ExitCode::FAILURE,
    })
}

fn setup() -> Result<Tools, String> {
    let root = workspace_root();
    std::env::set_current_dir(&root)
        .map_err(|e| format!("cannot enter {}: {e}", root.display()))?;
    let python = python_env(&root)?;
    let chromium = chromium()?;
    let foxglove_client = foxglove_client(&root)?;
    iproute2()?;
    nextest()?;
    Ok(Tools {
        python,
        chromium,
        foxglove_client,
    })
}

/// The workspace root: this crate's parent directory. `cargo run` says
/// where the crate is now; the path compiled in is only a fallback, since a
/// target directory copied from another checkout keeps that checkout's.
fn workspace_root() -> PathBuf {
    let manifest_dir = std::env::var_os("CARGO_MANIFEST_DIR")
        .map_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")), PathBuf::from);
    manifest_dir
        .parent()
        .expect("xtask lives in the workspace")
        .to_path_buf()
}

fn cargo() -> OsString {
    std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into())
}

/// A virtual environment with the reader's packages; its Python.
fn python_env(root: &Path) -> Result<PathBuf, String> {
    let venv = root.join("target/xtask/venv");
    let python = venv.join("bin/python");
    let requirements = std::fs::read(root.join(REQUIREMENTS))
        .map_err(|e| format!("cannot read {REQUIREMENTS}: {e}"))?;
    // The stamp holds the requirements the environment was made from: a
    // changed pin reinstalls, an unchanged one costs nothing.
    let stamp = venv.join("requirements.installed");
    if python.exists() && std::fs::read(&stamp).is_ok_and(|s| s == requirements) {
        return Ok(python);
    }
    let base = std::env::var_os("PYTHON").unwrap_or_else(|| "python3".into());
    if !python.exists() {
        step(&format!(
            "creating a Python environment in {}",
            venv.display()
        ));
        run(Command::new(&base).args(["-m", "venv"]).arg(&venv)).map_err(|e| {
            format!(
                "{e}\n  (a Python 3 with the venv module is needed; on Debian: \
                 apt-get install python3-venv, or set PYTHON to another interpreter)"
            )
        })?;
    }
    step(&format!(
        "installing the MCAP reader's packages ({REQUIREMENTS})"
    ));
    run(Command::new(&python).args([
        "-m",
        "pip",
        "install",
        "--quiet",
        "--disable-pip-version-check",
        "-r",
        REQUIREMENTS,
    ]))?;
    std::fs::write(&stamp, &requirements)
        .map_err(|e| format!("cannot write {}: {e}", stamp.display()))?;
    Ok(python)
}

/// Chromium for the browser test: `SWARM_CHROMIUM`, or Debian's, installed
/// when missing.
fn chromium() -> Result<PathBuf, String> {
    if let Some(path) = std::env::var_os("SWARM_CHROMIUM") {
        let path = PathBuf::from(path);
        return if path.exists() {
            Ok(path)
        } else {
            Err(format!(
                "SWARM_CHROMIUM is {}, which does not exist",
                path.display()
            ))
        };
    }
    let path = PathBuf::from(DEFAULT_CHROMIUM);
    if path.exists() {
        return Ok(path);
    }
    step("installing Debian's chromium (for the live view's browser test)");
    apt_install(&["chromium"], ", or set SWARM_CHROMIUM")?;
    if path.exists() {
        Ok(path)
    } else {
        Err(format!(
            "apt-get installed chromium but {DEFAULT_CHROMIUM} is not there"
        ))
    }
}

/// `ip`, with which the bridge's test makes its network namespaces.
fn iproute2() -> Result<(), String> {
    if on_path("ip") {
        return Ok(());
    }
    step("installing Debian's iproute2 (for the bridge's network-namespace test)");
    apt_install(&["iproute2"], "")
}

/// The Foxglove client's directory, its npm packages installed from its
/// lockfile.
fn foxglove_client(root: &Path) -> Result<PathBuf, String> {
    let dir = root.join(FOXGLOVE_CLIENT);
    let lock_path = dir.join("package-lock.json");
    let lock = std::fs::read(&lock_path)
        .map_err(|e| format!("cannot read {}: {e}", lock_path.display()))?;
    // As for the Python packages: a changed lockfile reinstalls.
    let stamp = dir.join("node_modules/.swarm-installed");
    let installed = std::fs::read(&stamp).is_ok_and(|s| s == lock);
    // The test runs `node` even when the packages are in place (a copied
    // tree); npm is needed only to install them.
    if !on_path("node") || (!installed && !on_path("npm")) {
        step("installing Debian's Node.js and npm (for the Foxglove client test)");
        apt_install(&["nodejs", "npm"], "")?;
    }
    if installed {
        return Ok(dir);
    }
    step(&format!(
        "installing the Foxglove client's npm packages ({FOXGLOVE_CLIENT})"
    ));
    run(Command::new("npm")
        .args(["ci", "--no-audit", "--no-fund", "--loglevel=error"])
        .current_dir(&dir))?;
    std::fs::write(&stamp, &lock).map_err(|e| format!("cannot write {}: {e}", stamp.display()))?;
    Ok(dir)
}

/// Installs Debian `packages`, through sudo when not root; `otherwise` is
/// added to the error when this user cannot.
fn apt_install(packages: &[&str], otherwise: &str) -> Result<(), String> {
    let root = is_root();
    if !root && !on_path("sudo") {
        return Err(format!(
            "{} missing and this user cannot install it: run \
             `apt-get install -y {}` as root{otherwise}",
            packages.join(" and "),
            packages.join(" ")
        ));
    }
    let apt = |args: &[&str]| {
        let mut cmd = if root {
            Command::new("apt-get")
        } else {
            let mut sudo = Command::new("sudo");
            sudo.arg("apt-get");
            sudo
        };
        // apt's progress lines would bury the test output; errors still show.
        cmd.args(args)
            .env("DEBIAN_FRONTEND", "noninteractive")
            .stdout(Stdio::null());
        run(&mut cmd)
    };
    apt(&["update", "-qq"])?;
    apt(&[&["install", "-y", "-qq"], packages].concat())
}

fn nextest() -> Result<(), String> {
    let installed = Command::new(cargo())
        .args(["nextest", "--version"])
        .output()
        .is_ok_and(|o| o.status.success());
    if installed {
        return Ok(());
    }
    step("installing cargo-nextest");
    run(Command::new(cargo()).args(["install", "--locked", "cargo-nextest"]))
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| o.stdout.trim_ascii() == b"0")
}

fn on_path(program: &str) -> bool {
    std::env::var_os("PATH")
        .is_some_and(|paths| std::env::split_paths(&paths).any(|dir| dir.join(program).is_file()))
}

fn step(what: &str) {
    eprintln!("xtask: {what}");
}

fn run(cmd: &mut Command) -> Result<(), String> {
    let shown = format!("{cmd:?}");
    let status = cmd
        .status()
        .map_err(|e| format!("cannot run {shown}: {e}"))?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("{shown} failed ({status})"))
    }
}
