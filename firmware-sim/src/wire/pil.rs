//! Processor-in-the-loop: the plant and the sensors run here, the firmware runs elsewhere (a
//! child process, a board on a serial port, the STM32F405 image in QEMU), in lockstep over the
//! frames of [`firmware::wire`]. Each period the harness sends the sensor samples and waits for
//! the firmware's answer; [`Remote`] is that side of the link, a [`Backend`] like the
//! in-process loop, so [`crate::flight::sim::fly_with`] flies both alike.
//!
//! Faults on the wire ([`WireFaults`], `--wire-faults`) are injected here, seeded, and counted
//! ([`WireStats`]):
//!
//! - `corrupt=P`: each frame to the firmware has one bit flipped with probability `P`; the
//!   firmware must refuse it ([`ToHost::Rejected`]) and miss the period;
//! - `drop=P`: each frame is lost with probability `P`; the firmware sees the gap in the tick
//!   numbers and misses the period;
//! - `late=P`: each answer arrives after its period with probability `P`; the ESCs keep their
//!   previous duty for that period;
//! - `silence=T`: from `T` seconds on, no answer reaches the harness. The firmware hears of it
//!   through [`Inputs::unanswered`] and latches zero throttle after
//!   [`firmware::wire::LINK_TIMEOUT_S`]; the harness's ESCs cut the throttle at the same
//!   timeout, as an ESC does when its commands stop.
//!
//! Each period draws one uniform number for corrupt, drop and late (at most one of them), so
//! the same seed injects the same faults whatever the link.

use crate::flight::sim::{measure, Backend, InProcess};
use crate::flight::spec::{FlightSpec, SimError};
use crate::rng::Rng;
use firmware::wire::{self, Answer, Hello, Inputs, ToFirmware, ToHost, MAX_FRAME};
use serde::Serialize;
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::UnixStream;
use std::time::Duration;

/// Where `scripts/pil-image.sh` puts the STM32F405 image, from the repository's root.
pub const PIL_IMAGE: &str =
    "boards/stm32f405/target/pil/thumbv7em-none-eabihf/release/bctt-stm32f405";

/// How long the harness waits for one answer before it gives the firmware up, s of wall time.
pub const ANSWER_TIMEOUT_S: u64 = 10;

/// The wire faults to inject.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct WireFaults {
    /// Probability that a frame to the firmware is corrupted.
    pub corrupt: f64,
    /// Probability that a frame to the firmware is lost.
    pub drop: f64,
    /// Probability that an answer arrives after its period.
    pub late: f64,
    /// From this time on no answer reaches the harness, s.
    pub silence_s: Option<f64>,
}

impl WireFaults {
    /// Parse `corrupt=P,drop=P,late=P,silence=T` (any subset, any order).
    pub fn parse(s: &str) -> Result<Self, String> {
        let mut f = Self::default();
        for item in s.split(',').map(str::trim).filter(|i| !i.is_empty()) {
            let (k, v) = item
                .split_once('=')
                .ok_or_else(|| format!("`{item}`: expected KIND=VALUE"))?;
            let v: f64 = v
                .trim()
                .parse()
                .map_err(|_| format!("`{item}`: `{v}` is not a number"))?;
            let p = |v: f64| {
                (0.0..=1.0)
                    .contains(&v)
                    .then_some(v)
                    .ok_or_else(|| format!("`{item}`: a probability is in [0, 1]"))
            };
            match k.trim() {
                "corrupt" => f.corrupt = p(v)?,
                "drop" => f.drop = p(v)?,
                "late" => f.late = p(v)?,
                "silence" if v.is_finite() && v >= 0.0 => f.silence_s = Some(v),
                "silence" => return Err(format!("`{item}`: a time is finite and >= 0")),
                other => {
                    return Err(format!(
                        "unknown wire fault `{other}` (corrupt, drop, late, silence)"
                    ))
                }
            }
        }
        if f.corrupt + f.drop + f.late > 1.0 {
            return Err("corrupt + drop + late exceed 1".into());
        }
        Ok(f)
    }
}

/// What happened on the wire.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct WireStats {
    /// Frames sent to the firmware (corrupted ones included).
    pub frames_sent: u64,
    /// Bytes sent, delimiters included.
    pub bytes_sent: u64,
    /// Bytes received.
    pub bytes_received: u64,
    /// Frames corrupted on purpose.
    pub corrupted: u64,
    /// Frames dropped on purpose.
    pub dropped: u64,
    /// Answers made late on purpose.
    pub late: u64,
    /// Answers lost to `silence`.
    pub silenced: u64,
    /// Frames the firmware refused.
    pub rejected: u64,
    /// Answers that failed to decode here.
    pub bad_answers: u64,
    /// The tick at which a silenced answer first carried a latched link fault.
    pub link_fault_tick: Option<u32>,
}

/// A socket polled without sleeping: a lockstep link waits a few microseconds for each answer,
/// and waking a blocked process costs more than that. Reads and writes give up after
/// [`ANSWER_TIMEOUT_S`] with [`std::io::ErrorKind::TimedOut`].
pub struct SpinStream(UnixStream);

impl SpinStream {
    /// Poll `s`.
    pub fn new(s: UnixStream) -> std::io::Result<Self> {
        s.set_nonblocking(true)?;
        Ok(Self(s))
    }

    fn retry<T>(
        &mut self,
        mut op: impl FnMut(&mut UnixStream) -> std::io::Result<T>,
    ) -> std::io::Result<T> {
        let mut spins = 0u32;
        let mut since: Option<std::time::Instant> = None;
        loop {
            match op(&mut self.0) {
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    spins += 1;
                    if spins % 4096 == 0 {
                        let start = *since.get_or_insert_with(std::time::Instant::now);
                        if start.elapsed() > answer_timeout() {
                            return Err(std::io::ErrorKind::TimedOut.into());
                        }
                        std::thread::yield_now();
                    } else {
                        std::hint::spin_loop();
                    }
                }
                other => return other,
            }
        }
    }
}

impl Read for SpinStream {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.retry(|s| s.read(buf))
    }
}

impl Write for SpinStream {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.retry(|s| s.write(buf))
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// A child process that is killed when dropped.
struct ChildGuard(std::process::Child);

impl Drop for ChildGuard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The harness's side of the link.
pub struct Remote {
    reader: BufReader<Box<dyn Read + Send>>,
    writer: Box<dyn Write + Send>,
    faults: WireFaults,
    rng: Rng,
    dt: f64,
    /// What happened so far.
    pub stats: WireStats,
    frame: Vec<u8>,
    _child: Option<ChildGuard>,
}

fn link_error(what: impl std::fmt::Display) -> SimError {
    SimError::Spec(format!("wire: {what}"))
}

impl Remote {
    /// Start a flight of `spec` on the firmware at the other end of `reader` and `writer`: send
    /// [`Hello`] and check that the firmware flies the configuration `spec` builds.
    pub fn connect(
        reader: Box<dyn Read + Send>,
        writer: Box<dyn Write + Send>,
        spec: &FlightSpec,
        faults: WireFaults,
        detail: bool,
    ) -> Result<Self, SimError> {
        let expected = InProcess::new(spec)?.fingerprint();
        let mut r = Self {
            reader: BufReader::with_capacity(1 << 16, reader),
            writer,
            faults,
            // A stream of its own, so that the wire faults draw nothing from the others.
            rng: Rng::for_flight(spec.faults.seed, 0x7769_7265),
            dt: 1.0 / spec.rate_hz,
            stats: WireStats::default(),
            frame: Vec::with_capacity(MAX_FRAME),
            _child: None,
        };
        r.send(
            &ToFirmware::Hello(Hello {
                fingerprint: expected,
                initial: measure(&spec.initial),
                detail,
            }),
            false,
        )?;
        match r.recv()? {
            Ok(ToHost::Ready { fingerprint }) if fingerprint == expected => Ok(r),
            Ok(ToHost::Ready { fingerprint }) => Err(link_error(format!(
                "the firmware flies configuration {fingerprint:#018x}, this flight needs \
                 {expected:#018x}: flash an image built for these options, or fly the image's own \
                 (the paper flight, `robust-id` gains, ideal sensors, 1 kHz)"
            ))),
            other => Err(link_error(format!("expected Ready, got {other:?}"))),
        }
    }

    /// Spawn `program` with `args` and talk to it over a socket pair as its stdin and stdout.
    pub fn spawn(
        program: &std::path::Path,
        args: &[String],
        spec: &FlightSpec,
        faults: WireFaults,
        detail: bool,
    ) -> Result<Self, SimError> {
        let io = |e: std::io::Error| link_error(format!("socket pair: {e}"));
        let (ours, theirs) = UnixStream::pair().map_err(io)?;
        let theirs_out = theirs.try_clone().map_err(io)?;
        let child = std::process::Command::new(program)
            .args(args)
            .stdin(std::process::Stdio::from(std::os::fd::OwnedFd::from(
                theirs,
            )))
            .stdout(std::process::Stdio::from(std::os::fd::OwnedFd::from(
                theirs_out,
            )))
            .stderr(std::process::Stdio::inherit())
            .spawn()
            .map_err(|e| link_error(format!("cannot start {}: {e}", program.display())))?;
        let guard = ChildGuard(child);
        let reader = SpinStream::new(ours.try_clone().map_err(io)?).map_err(io)?;
        let writer = SpinStream::new(ours).map_err(io)?;
        let mut r = Self::connect(Box::new(reader), Box::new(writer), spec, faults, detail)?;
        r._child = Some(guard);
        Ok(r)
    }

    /// The firmware as a child process: `bctt-firmware` beside this executable (or where
    /// `BCTT_FIRMWARE` says), flying `args` (`cli::ChildArgs`, passed as JSON).
    pub fn child(
        args: &impl Serialize,
        spec: &FlightSpec,
        faults: WireFaults,
        detail: bool,
    ) -> Result<Self, SimError> {
        let program = firmware_program()?;
        let json = serde_json::to_string(args).map_err(|e| link_error(e.to_string()))?;
        Self::spawn(&program, &[json], spec, faults, detail)
    }

    /// A board on the serial port `path` at `baud`.
    pub fn serial(
        path: &std::path::Path,
        baud: u32,
        spec: &FlightSpec,
        faults: WireFaults,
        detail: bool,
    ) -> Result<Self, SimError> {
        let name = path.to_string_lossy();
        let port = serialport::new(name.as_ref(), baud)
            .timeout(answer_timeout())
            .open_native()
            .map_err(|e| link_error(format!("cannot open {name}: {e}")))?;
        let reader = port
            .try_clone_native()
            .map_err(|e| link_error(format!("{name}: {e}")))?;
        Self::connect(Box::new(reader), Box::new(port), spec, faults, detail)
    }

    /// The STM32F405 image (`--features pil`) in QEMU's `netduinoplus2`, its USART1 on a Unix
    /// socket that QEMU connects to.
    pub fn qemu(
        image: Option<&std::path::Path>,
        spec: &FlightSpec,
        faults: WireFaults,
        detail: bool,
    ) -> Result<Self, SimError> {
        let image = image.unwrap_or(std::path::Path::new(PIL_IMAGE));
        if !image.is_file() {
            return Err(link_error(format!(
                "no image at {}: build it with `bash scripts/pil-image.sh` (or give --image)",
                image.display()
            )));
        }
        let io = |e: std::io::Error| link_error(format!("QEMU's socket: {e}"));
        let sock = std::env::temp_dir().join(format!("bctt-pil-{}.sock", std::process::id()));
        let _ = std::fs::remove_file(&sock);
        let listener = std::os::unix::net::UnixListener::bind(&sock).map_err(io)?;
        let child = std::process::Command::new("qemu-system-arm")
            .args([
                "-M",
                "netduinoplus2",
                "-display",
                "none",
                "-monitor",
                "none",
            ])
            .args(["-semihosting-config", "enable=on,target=native", "-kernel"])
            .arg(image)
            .arg("-chardev")
            .arg(format!("socket,id=wire,path={}", sock.display()))
            .args(["-serial", "chardev:wire"])
            .stdin(std::process::Stdio::null())
            .spawn()
            .map_err(|e| link_error(format!("cannot start qemu-system-arm: {e}")))?;
        let guard = ChildGuard(child);
        listener.set_nonblocking(true).map_err(io)?;
        let start = std::time::Instant::now();
        let stream = loop {
            match listener.accept() {
                Ok((s, _)) => break s,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    if start.elapsed() > answer_timeout() {
                        return Err(link_error("QEMU did not connect"));
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(e) => return Err(io(e)),
            }
        };
        let _ = std::fs::remove_file(&sock);
        // Blocking reads: QEMU needs both of a small machine's cores (the emulated CPU and its
        // I/O thread), and a polling harness would take one of them.
        stream.set_nonblocking(false).map_err(io)?;
        stream
            .set_read_timeout(Some(answer_timeout()))
            .map_err(io)?;
        let mut reader = BufReader::new(stream.try_clone().map_err(io)?);
        // The image announces itself once its USART is on; anything sent before is lost.
        let mut boot = Vec::new();
        reader
            .read_until(0, &mut boot)
            .map_err(|e| link_error(format!("the image did not start: {e}")))?;
        // The buffered reader goes on: whatever it read past the announcement stays in it.
        let mut r = Self::connect(Box::new(reader), Box::new(stream), spec, faults, detail)?;
        r._child = Some(guard);
        Ok(r)
    }

    fn send(&mut self, msg: &ToFirmware, corrupt: bool) -> Result<(), SimError> {
        let mut out = [0u8; MAX_FRAME];
        let n = wire::encode(msg, &mut out).map_err(|e| link_error(format!("{e:?}")))?;
        if corrupt {
            // One bit of one byte before the delimiter, never making a new delimiter: the frame
            // stays one frame, which the firmware must refuse.
            let i = self.rng.index(n - 1);
            let mut bit = self.rng.index(8);
            if out[i] ^ (1 << bit) == 0 {
                bit = (bit + 1) % 8;
            }
            out[i] ^= 1 << bit;
        }
        self.writer
            .write_all(&out[..n])
            .and_then(|()| self.writer.flush())
            .map_err(|e| link_error(format!("cannot send: {e}")))?;
        self.stats.frames_sent += 1;
        self.stats.bytes_sent += n as u64;
        Ok(())
    }

    /// The next frame from the firmware, decoded (or why it did not decode).
    fn recv(&mut self) -> Result<Result<ToHost, wire::WireError>, SimError> {
        self.frame.clear();
        let n = self.reader.read_until(0, &mut self.frame).map_err(|e| {
            link_error(format!(
                "no answer: {e} (the firmware stopped answering within {ANSWER_TIMEOUT_S} s)"
            ))
        })?;
        if n == 0 || self.frame.last() != Some(&0) {
            return Err(link_error("the firmware closed the link"));
        }
        self.stats.bytes_received += n as u64;
        Ok(wire::decode_delimited(&mut self.frame).unwrap_or(Err(wire::WireError::Short)))
    }

    /// The answer to the frame just sent.
    fn answer(&mut self, tick: u32) -> Result<Option<Answer>, SimError> {
        let mut reply = self.recv()?;
        // A board that booted while the link was open announced itself once more.
        while let Ok(ToHost::Ready { .. }) = reply {
            reply = self.recv()?;
        }
        match reply {
            Ok(ToHost::Answer(a)) if a.tick == tick => Ok(Some(a)),
            Ok(ToHost::Rejected(_)) => {
                self.stats.rejected += 1;
                Ok(None)
            }
            Ok(other) => Err(link_error(format!(
                "tick {tick}: unexpected answer {other:?}"
            ))),
            Err(_) => {
                self.stats.bad_answers += 1;
                Ok(None)
            }
        }
    }
}

impl Backend for Remote {
    fn exchange(&mut self, inputs: &Inputs) -> Result<Option<Answer>, SimError> {
        let f = self.faults;
        let u = if f.corrupt + f.drop + f.late > 0.0 {
            self.rng.unit()
        } else {
            1.0
        };
        let t = f64::from(inputs.tick) * self.dt;
        if u < f.drop {
            self.stats.dropped += 1;
            return Ok(None);
        }
        let corrupt = u < f.drop + f.corrupt;
        if corrupt {
            self.stats.corrupted += 1;
        }
        self.send(&ToFirmware::Tick(*inputs), corrupt)?;
        let answer = self.answer(inputs.tick)?;
        if f.silence_s.is_some_and(|s| t >= s) {
            self.stats.silenced += 1;
            if let Some(a) = &answer {
                if matches!(a.fault, Some(firmware::Fault::Link(_))) {
                    self.stats.link_fault_tick.get_or_insert(a.tick);
                }
            }
            return Ok(None);
        }
        if !corrupt && u < f.drop + f.corrupt + f.late {
            self.stats.late += 1;
            return Ok(None);
        }
        Ok(answer)
    }
}

/// Serve the firmware on a link: answer [`Hello`] with the fingerprint of the loop `build`
/// makes, and every [`Inputs`] frame with the loop's answer, until the link closes. This is the
/// body of the child process and of a board stand-in.
pub fn serve(
    reader: &mut dyn BufRead,
    writer: &mut dyn Write,
    build: &dyn Fn(&Hello) -> Result<InProcess, SimError>,
) -> Result<(), SimError> {
    let mut fw: Option<InProcess> = None;
    let mut frame = Vec::with_capacity(MAX_FRAME);
    let mut out = [0u8; MAX_FRAME];
    loop {
        frame.clear();
        let n = reader
            .read_until(0, &mut frame)
            .map_err(|e| link_error(format!("cannot read: {e}")))?;
        // The link closed, at a frame's end or in the middle of one.
        if n == 0 || frame.last() != Some(&0) {
            return Ok(());
        }
        let reply = match wire::decode_delimited::<ToFirmware>(&mut frame) {
            // A lone delimiter carries nothing.
            None => continue,
            Some(Ok(ToFirmware::Hello(h))) => {
                let f = build(&h)?;
                let reply = ToHost::Ready {
                    fingerprint: f.fingerprint(),
                };
                fw = Some(f.with_detail(h.detail));
                reply
            }
            Some(Ok(ToFirmware::Tick(inputs))) => match &mut fw {
                Some(f) => f.answer(&inputs),
                None => ToHost::Rejected(wire::WireError::Decode),
            },
            Some(Err(e)) => match &mut fw {
                Some(f) => f.reject(e),
                None => ToHost::Rejected(e),
            },
        };
        let m = wire::encode(&reply, &mut out).map_err(|e| link_error(format!("{e:?}")))?;
        writer
            .write_all(&out[..m])
            .and_then(|()| writer.flush())
            .map_err(|e| link_error(format!("cannot answer: {e}")))?;
    }
}

/// Where `bctt-firmware` is: `BCTT_FIRMWARE`, else beside this executable or one directory up
/// (a test binary runs from `target/*/deps`).
fn firmware_program() -> Result<std::path::PathBuf, SimError> {
    if let Some(p) = std::env::var_os("BCTT_FIRMWARE") {
        return Ok(p.into());
    }
    let exe = std::env::current_exe().map_err(|e| link_error(e.to_string()))?;
    let name = format!("bctt-firmware{}", std::env::consts::EXE_SUFFIX);
    exe.ancestors()
        .skip(1)
        .take(2)
        .map(|d| d.join(&name))
        .find(|p| p.is_file())
        .ok_or_else(|| {
            link_error(format!(
                "no {name} beside {}: build it with `cargo build --release -p firmware-sim`",
                exe.display()
            ))
        })
}

/// One line on what happened on the wire.
pub fn describe(w: &WireStats) -> String {
    let mut s = format!(
        "wire: {} frames sent ({} B), {} B received; injected {} corrupted, {} dropped, {} late, \
         {} silenced; the firmware refused {}; {} answers failed to decode",
        w.frames_sent,
        w.bytes_sent,
        w.bytes_received,
        w.corrupted,
        w.dropped,
        w.late,
        w.silenced,
        w.rejected,
        w.bad_answers
    );
    if let Some(t) = w.link_fault_tick {
        s += &format!("; the firmware latched its link fault at tick {t}");
    }
    s
}

/// The answer timeout as a [`Duration`].
pub fn answer_timeout() -> Duration {
    Duration::from_secs(ANSWER_TIMEOUT_S)
}
