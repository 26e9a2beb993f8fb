//! The node as Cortex-M4F firmware under QEMU (`mps2-an386`): build or find the image,
//! start `qemu-system-arm` with UART0 on a TCP socket the harness listens on (`nodelay`),
//! and exchange lock-step (the envelope of `firmware/src/lib.rs`). Every wait has a
//! timeout: a QEMU that fails to start, hangs or dies is an error, never a hang, and QEMU
//! is killed when the link is dropped.

use crate::link::{NodeLink, Replies};
use crate::Error;
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The firmware crate (`firmware/` beside the workspace members).
pub fn firmware_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../firmware")
}

/// Builds a binary of the shipped firmware crate ([`firmware_dir`]): [`build_image_in`].
pub fn build_image(bin: &str, noise: f64) -> Result<PathBuf, Error> {
    build_image_in(&firmware_dir(), bin, noise)
}

/// Builds binary `bin` of the firmware crate at `dir` (release, its own target, normally
/// thumbv7em-none-eabihf from its `.cargo/config.toml`) with the compiled-in noise bound
/// `noise` (`DTMPC_NOISE`) and returns the ELF's path. Cargo does nothing when it is up to
/// date. An image not linked with flip-link is refused
/// ([`crate::link::elf::Footprint::stack_below_statics`]).
pub fn build_image_in(dir: &Path, bin: &str, noise: f64) -> Result<PathBuf, Error> {
    let status = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .args(["build", "--release", "--quiet", "--bin", bin])
        .current_dir(dir)
        .env("DTMPC_NOISE", format!("{noise:?}"))
        .env_remove("RUSTFLAGS")
        .env_remove("CARGO_TARGET_DIR")
        .env_remove("CARGO_BUILD_TARGET")
        .status()
        .map_err(|e| Error::Firmware(format!("cannot run cargo in {}: {e}", dir.display())))?;
    if !status.success() {
        return Err(Error::Firmware(format!(
            "building the firmware image {bin} in {} failed (needs `rustup target add thumbv7em-none-eabihf` and `cargo install flip-link`)",
            dir.display()
        )));
    }
    let elf = dir.join("target/thumbv7em-none-eabihf/release").join(bin);
    if !elf.exists() {
        return Err(Error::Firmware(format!(
            "no image at {} (the crate's `.cargo/config.toml` must set `target = \"thumbv7em-none-eabihf\"`)",
            elf.display()
        )));
    }
    if !crate::link::elf::footprint(&elf)?.stack_below_statics {
        return Err(Error::Firmware(format!(
            "{}: not linked with flip-link (the stack sits above .data/.bss, so an overflow would overwrite the node's state unseen): `cargo install flip-link` and set `linker = \"flip-link\"` in the crate's .cargo/config.toml (as firmware/.cargo/config.toml does)",
            elf.display()
        )));
    }
    Ok(elf)
}

/// Starts `qemu-system-arm` on the mps2-an386 (Cortex-M4) with `elf`, no display or
/// monitor, and `args`; stderr is kept for error messages.
fn spawn_qemu(elf: &Path, args: &[&str], stdout: Stdio) -> Result<Child, Error> {
    Command::new("qemu-system-arm")
        .args(["-machine", "mps2-an386", "-cpu", "cortex-m4"])
        .args(["-display", "none", "-monitor", "none"])
        .args(args)
        .arg("-kernel")
        .arg(elf)
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| {
            Error::Firmware(format!(
                "cannot start qemu-system-arm (apt-get install qemu-system-arm): {e}"
            ))
        })
}

/// A running QEMU with the node image.
pub struct QemuLink {
    child: Child,
    stream: TcpStream,
    /// The same socket, buffered for reading (the node answers byte by byte).
    reader: std::io::BufReader<TcpStream>,
    timeout: Duration,
    static_bytes: Option<usize>,
}

fn stderr_of(child: &mut Child) -> String {
    let mut s = String::new();
    if let Some(e) = child.stderr.as_mut() {
        let _ = e.read_to_string(&mut s);
    }
    s.trim().to_string()
}

impl QemuLink {
    /// Starts QEMU on `elf` with `extra` arguments and waits (at most `timeout`) for UART0
    /// to connect.
    pub fn start(elf: &Path, extra: &[&str], timeout: Duration) -> Result<Self, Error> {
        if !elf.is_file() {
            return Err(Error::Firmware(format!(
                "no firmware image at {}",
                elf.display()
            )));
        }
        let listener = TcpListener::bind("127.0.0.1:0")
            .map_err(|e| Error::Firmware(format!("cannot listen: {e}")))?;
        let port = listener.local_addr().map_err(socket)?.port();
        listener.set_nonblocking(true).map_err(socket)?;
        let serial = format!("tcp:127.0.0.1:{port},nodelay=on");
        let mut args = vec!["-serial", serial.as_str()];
        args.extend_from_slice(extra);
        let mut child = spawn_qemu(elf, &args, Stdio::null())?;
        let deadline = Instant::now() + timeout;
        let stream = loop {
            match listener.accept() {
                Ok((s, _)) => break s,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    if let Ok(Some(status)) = child.try_wait() {
                        return Err(Error::Firmware(format!(
                            "qemu-system-arm exited ({status}) before connecting: {}",
                            stderr_of(&mut child)
                        )));
                    }
                    if Instant::now() > deadline {
                        let _ = child.kill();
                        let _ = child.wait();
                        return Err(Error::Firmware(format!(
                            "qemu-system-arm did not connect within {timeout:?}"
                        )));
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(e) => {
                    let _ = child.kill();
                    let _ = child.wait();
                    return Err(Error::Firmware(format!("accept failed: {e}")));
                }
            }
        };
        // QEMU opens the serial socket before it loads the image: give it a moment to fail.
        std::thread::sleep(Duration::from_millis(150));
        if let Ok(Some(status)) = child.try_wait() {
            return Err(Error::Firmware(format!(
                "qemu-system-arm exited ({status}) after connecting: {}",
                stderr_of(&mut child)
            )));
        }
        stream
            .set_nonblocking(false)
            .and_then(|_| stream.set_nodelay(true))
            .and_then(|_| stream.set_read_timeout(Some(timeout)))
            .and_then(|_| stream.set_write_timeout(Some(timeout)))
            .map_err(socket)?;
        let static_bytes = crate::link::elf::footprint(elf).ok().map(|f| f.static_ram);
        let reader = std::io::BufReader::new(stream.try_clone().map_err(socket)?);
        Ok(Self {
            child,
            stream,
            reader,
            timeout,
            static_bytes,
        })
    }

    /// Writes raw bytes and reads the node's answer to an exchange (for tests of the
    /// timeouts).
    pub fn exchange_raw(&mut self, bytes: &[u8]) -> Result<(), Error> {
        self.stream
            .write_all(bytes)
            .map_err(|e| Error::Link(format!("cannot write to QEMU: {e}")))?;
        self.read_answer().map(|_| ())
    }

    /// The node's answer to an exchange: tagged frames, the timing record, `0xFF`
    /// (the envelope of `firmware/src/lib.rs`).
    fn read_answer(&mut self) -> Result<Replies, Error> {
        let mut r = Replies::default();
        loop {
            let to_host = match self.read_byte()? {
                0xFF => return Ok(r),
                0x01 => true,
                0x02 => false,
                0x04 => {
                    let mut word = || -> Result<u32, Error> {
                        let mut b = [0u8; 4];
                        for x in &mut b {
                            *x = self.read_byte()?;
                        }
                        Ok(u32::from_le_bytes(b))
                    };
                    let (work_ticks, command_ticks, identify_ticks) = (word()?, word()?, word()?);
                    let flags = self.read_byte()?;
                    r.timing = Some(crate::link::ExchangeTiming {
                        work_ticks,
                        command_ticks,
                        identify_ticks,
                        update_completed: flags & 1 != 0,
                        update_running: flags & 2 != 0,
                    });
                    continue;
                }
                other => {
                    return Err(Error::Link(format!(
                        "bad envelope tag {other:#04x} from the node"
                    )))
                }
            };
            let mut frame = Vec::new();
            loop {
                let b = self.read_byte()?;
                frame.push(b);
                if b == 0 {
                    break;
                }
            }
            if to_host {
                r.host.extend_from_slice(&frame);
            } else {
                r.bus.extend_from_slice(&frame);
            }
        }
    }

    /// Kills QEMU (for tests of a dying node).
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// The node's stack high-water mark (bytes), painted at boot.
    pub fn stack_high_water(&mut self) -> Result<u32, Error> {
        self.stream
            .write_all(&[0xFF, 0xFF])
            .map_err(|e| Error::Link(format!("cannot write to QEMU: {e}")))?;
        if self.read_byte()? != 0x03 {
            return Err(Error::Link("bad answer to the stack query".into()));
        }
        let mut b = [0u8; 4];
        for x in &mut b {
            *x = self.read_byte()?;
        }
        if self.read_byte()? != 0xFF {
            return Err(Error::Link("bad end of the stack query".into()));
        }
        Ok(u32::from_le_bytes(b))
    }

    fn read_byte(&mut self) -> Result<u8, Error> {
        let mut b = [0u8; 1];
        match self.reader.read_exact(&mut b) {
            Ok(()) => Ok(b[0]),
            Err(e) => {
                let died = matches!(self.child.try_wait(), Ok(Some(_)));
                Err(Error::Link(if died {
                    format!("QEMU died: {}", stderr_of(&mut self.child))
                } else {
                    format!("QEMU did not answer within {:?}: {e}", self.timeout)
                }))
            }
        }
    }
}

impl NodeLink for QemuLink {
    fn exchange(&mut self, host: &[u8], bus: &[u8]) -> Result<Replies, Error> {
        let mut msg = Vec::with_capacity(host.len() + bus.len() + 4);
        for part in [host, bus] {
            // 0xFFFF as the host length is the stack query.
            let n = u16::try_from(part.len())
                .ok()
                .filter(|n| *n < u16::MAX)
                .ok_or_else(|| Error::Link("exchange too large".into()))?;
            msg.extend_from_slice(&n.to_le_bytes());
            msg.extend_from_slice(part);
        }
        self.stream
            .write_all(&msg)
            .map_err(|e| Error::Link(format!("cannot write to QEMU: {e}")))?;
        self.read_answer()
    }
    fn node_static_bytes(&self) -> Option<usize> {
        self.static_bytes
    }
}

impl Drop for QemuLink {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Runs a measurement image to completion under `-icount shift=0` with semihosting and
/// returns its `key=value` lines (at most `timeout` of wall time).
pub fn run_measurement(elf: &Path, timeout: Duration) -> Result<Vec<(String, u64)>, Error> {
    let args = [
        "-serial",
        "null",
        "-semihosting-config",
        "enable=on,target=native",
        "-icount",
        "shift=0",
    ];
    let mut child = spawn_qemu(elf, &args, Stdio::piped())?;
    let deadline = Instant::now() + timeout;
    let status = loop {
        match child.try_wait() {
            Ok(Some(s)) => break s,
            Ok(None) if Instant::now() > deadline => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(Error::Firmware(format!(
                    "the measurement image did not finish within {timeout:?}"
                )));
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => return Err(Error::Firmware(format!("cannot wait for QEMU: {e}"))),
        }
    };
    let mut out = String::new();
    if let Some(o) = child.stdout.as_mut() {
        let _ = o.read_to_string(&mut out);
    }
    if !status.success() {
        return Err(Error::Firmware(format!(
            "the measurement image failed ({status}): {out} {}",
            stderr_of(&mut child)
        )));
    }
    Ok(out
        .lines()
        .filter_map(|l| {
            let (k, v) = l.split_once('=')?;
            Some((k.trim().to_string(), v.trim().parse().ok()?))
        })
        .collect())
}

/// The QEMU serial socket failed.
fn socket(e: std::io::Error) -> Error {
    Error::Link(format!("the QEMU serial socket: {e}"))
}
