//! The commands that fly one flight and show it: `run`, `pil` and `compare`, with their
//! progress, plots, review pages and telemetry logs.

use crate::cli::flags::{
    flag_error, flight_spec, CliError, ControllerKind, FlightArgs, PilArgs, RunArgs,
};
use crate::flight::metrics::IaeHistory;
use crate::flight::observe::{CsvLog, Observer};
use crate::flight::sim::{self, FlightResult};
use crate::flight::spec::{FlightSpec, SimError, Traj};
use crate::show::plots::{self, Trace};
use crate::show::{report, review};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The firmware child's command line: the flight options, as JSON.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct ChildArgs {
    /// The flight.
    pub flight: FlightArgs,
    /// Which controller.
    pub controller: ControllerKind,
}

/// The child's loop for `args`, checked against the `Hello` it was sent.
pub fn child_firmware(
    args: &ChildArgs,
    hello: &firmware::wire::Hello,
) -> Result<sim::InProcess, SimError> {
    let spec =
        flight_spec(&args.flight, args.controller).map_err(|e| SimError::Spec(e.to_string()))?;
    if sim::measure(&spec.initial) != hello.initial {
        return Err(SimError::Spec(
            "wire: the flight starts elsewhere than this firmware's".into(),
        ));
    }
    sim::InProcess::new(&spec)
}

/// A progress bar that appears only once a flight has taken more than a second of wall time.
pub struct Progress {
    bar: indicatif::ProgressBar,
    start: Instant,
    shown: bool,
}

impl Progress {
    /// A hidden bar labelled `label`.
    pub fn new(label: &str) -> Self {
        let bar = indicatif::ProgressBar::with_draw_target(
            Some(0),
            indicatif::ProgressDrawTarget::hidden(),
        );
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:40}] {percent:>3}% {elapsed_precise} (eta {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        bar.set_prefix(label.to_owned());
        Self {
            bar,
            start: Instant::now(),
            shown: false,
        }
    }

    /// Report `done` of `total`.
    pub fn update(&mut self, done: u64, total: u64) {
        if !self.shown && self.start.elapsed().as_secs_f64() > 1.0 {
            self.bar
                .set_draw_target(indicatif::ProgressDrawTarget::stderr());
            self.shown = true;
        }
        self.bar.set_length(total);
        self.bar.set_position(done);
    }

    /// Remove the bar.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// Fly one spec with progress, an optional log and an optional trace for plots.
pub fn fly_reporting(
    spec: &FlightSpec,
    log: Option<&Path>,
    trace: Option<&mut dyn Observer>,
    label: &str,
    backend: Option<&mut dyn sim::Backend>,
) -> Result<(FlightResult, f64), CliError> {
    let mut progress = Progress::new(label);
    let t0 = Instant::now();
    let mut on_progress = |d, t| progress.update(d, t);
    let mut own;
    let backend: &mut dyn sim::Backend = match backend {
        Some(b) => b,
        None => {
            own = sim::InProcess::new(spec).map_err(CliError::Sim)?;
            &mut own
        }
    };
    let mut no_trace = ();
    let trace: &mut dyn Observer = match trace {
        Some(t) => t,
        None => &mut no_trace,
    };
    let result = match log {
        Some(path) => {
            let file = crate::atomic::AtomicFile::create(path).map_err(|e| {
                flag_error("--log", format!("cannot write {}: {e}", path.display()))
            })?;
            let mut csv = CsvLog::new(std::io::BufWriter::with_capacity(1 << 20, file))
                .map_err(|e| CliError::Sim(SimError::Io(e)))?;
            let r = sim::fly_with(spec, backend, &mut (&mut csv, trace), &mut on_progress)
                .map_err(CliError::Sim)?;
            let w = csv.finish().map_err(|e| CliError::Sim(SimError::Io(e)))?;
            let file = w
                .into_inner()
                .map_err(|e| CliError::Sim(SimError::Io(e.into_error())))?;
            file.commit().map_err(|e| CliError::Sim(SimError::Io(e)))?;
            r
        }
        None => sim::fly_with(spec, backend, trace, &mut on_progress).map_err(CliError::Sim)?,
    };
    progress.finish();
    Ok((result, t0.elapsed().as_secs_f64()))
}

pub(crate) fn write_plots(
    dir: &Path,
    f: impl FnOnce() -> Result<Vec<PathBuf>, Box<dyn std::error::Error>>,
) -> Result<(), CliError> {
    let files = f().map_err(|e| {
        flag_error(
            "--plots",
            format!("cannot write figures into {}: {e}", dir.display()),
        )
    })?;
    for f in files {
        eprintln!("wrote {}", f.display());
    }
    Ok(())
}

pub(crate) fn check_plot_dir(dir: &Option<PathBuf>) -> Result<(), CliError> {
    if let Some(d) = dir {
        std::fs::create_dir_all(d)
            .map_err(|e| flag_error("--plots", format!("cannot create {}: {e}", d.display())))?;
    }
    Ok(())
}

/// The review page's file, opened before the flight so that a bad path fails at once.
pub(crate) fn open_report(
    path: &Option<PathBuf>,
) -> Result<Option<crate::atomic::AtomicFile>, CliError> {
    path.as_ref()
        .map(|p| {
            crate::atomic::AtomicFile::create(p)
                .map_err(|e| flag_error("--report", format!("cannot write {}: {e}", p.display())))
        })
        .transpose()
}

pub(crate) fn figures_or_error(
    f: Result<Vec<plots::Figure>, Box<dyn std::error::Error>>,
) -> Result<Vec<plots::Figure>, CliError> {
    f.map_err(|e| flag_error("--plots", format!("cannot draw the figures: {e}")))
}

pub(crate) fn save_page(
    file: crate::atomic::AtomicFile,
    page: &str,
    path: &Path,
) -> Result<(), CliError> {
    review::write_page(file, page)
        .map_err(|e| flag_error("--report", format!("cannot write {}: {e}", path.display())))?;
    eprintln!("wrote {}", path.display());
    Ok(())
}

/// The `.tlog` writer of `--tlog`, when asked for.
type TlogFile = crate::show::tlog::Tlog<std::io::BufWriter<crate::atomic::AtomicFile>>;

pub(crate) fn open_tlog(
    path: &Option<PathBuf>,
    rate_hz: f64,
) -> Result<Option<TlogFile>, CliError> {
    let Some(path) = path else {
        return Ok(None);
    };
    let file = crate::atomic::AtomicFile::create(path)
        .map_err(|e| flag_error("--tlog", format!("cannot write {}: {e}", path.display())))?;
    Ok(Some(crate::show::tlog::Tlog::new(
        std::io::BufWriter::new(file),
        rate_hz,
    )))
}

pub(crate) fn close_tlog(t: TlogFile, path: &Path) -> Result<(), CliError> {
    let fail =
        |e: std::io::Error| flag_error("--tlog", format!("cannot write {}: {e}", path.display()));
    let w = t.finish().map_err(fail)?;
    let file = w.into_inner().map_err(|e| fail(e.into_error()))?;
    file.commit().map_err(fail)
}

pub(crate) fn run(a: &RunArgs, out: &mut dyn Write) -> Result<bool, CliError> {
    let mut spec = flight_spec(&a.flight, a.flight.controller)?;
    if let Some(path) = &a.rc {
        let script = crate::flight::rc::RcScript::read(path).map_err(CliError::Input)?;
        spec.rc = Some(std::sync::Arc::new(script));
    }
    run_spec(a, &spec, None, out)
}

/// `run` of `spec`, in process or against the firmware at the far end of `remote`.
pub(crate) fn run_spec(
    a: &RunArgs,
    spec: &FlightSpec,
    mut remote: Option<&mut crate::wire::pil::Remote>,
    out: &mut dyn Write,
) -> Result<bool, CliError> {
    check_plot_dir(&a.flight.plots)?;
    let report_file = open_report(&a.flight.report)?;
    let ticks = (spec.duration_s * spec.rate_hz).round() as u64;
    let drawn = a.flight.plots.is_some() || report_file.is_some();
    let mut trace = drawn.then(|| Trace::new(ticks, 5000));
    let kind = spec.controller.kind();
    let mut step = match &spec.trajectory {
        Traj::Step(s) => Some(crate::flight::metrics::StepWatch::new(*s)),
        _ => None,
    };
    let mut tlog = open_tlog(&a.tlog, spec.rate_hz)?;
    let (r, wall) = {
        let mut obs = ((trace.as_mut(), step.as_mut()), tlog.as_mut());
        let backend = remote.as_deref_mut().map(|r| r as &mut dyn sim::Backend);
        fly_reporting(spec, a.log.as_deref(), Some(&mut obs), kind, backend)?
    };
    if let (Some(t), Some(path)) = (tlog, &a.tlog) {
        close_tlog(t, path)?;
    }
    let wire = remote.as_ref().map(|r| r.stats);
    let response = step
        .as_ref()
        .map(crate::flight::metrics::StepWatch::response);
    if a.flight.json {
        let mut v = report::to_json(spec, &r, wall);
        if let (Some(resp), Some(o)) = (response, v.as_object_mut()) {
            o.insert(
                "step".into(),
                serde_json::to_value(resp).unwrap_or_default(),
            );
        }
        if let (Some(w), Some(o)) = (wire, v.as_object_mut()) {
            o.insert("wire".into(), serde_json::to_value(w).unwrap_or_default());
        }
        if let (true, Some(o)) = (spec.rc.is_some(), v.as_object_mut()) {
            o.insert("arming".into(), report::arming_json(&r));
        }
        let _ = writeln!(out, "{v}");
    } else {
        let _ = write!(out, "{}", report::to_table(spec, &r, wall));
        if spec.rc.is_some() {
            let _ = write!(out, "{}", report::arming_lines(&r));
        }
        if let Some(w) = wire {
            let _ = writeln!(out, "{}", crate::wire::pil::describe(&w));
        }
        if let Some(s) = response {
            let f = |v: Option<f64>| v.map_or_else(|| "—".to_owned(), |v| format!("{v:.2} s"));
            let _ = writeln!(
                out,
                "step of {:.2} m in {}: rise (10-90 %) {}, overshoot {:.1} %, settled to {} m after {}",
                s.size_m,
                ["x", "y", "z"][s.axis],
                f(s.rise_s),
                100.0 * s.overshoot,
                crate::flight::metrics::STEP_SETTLE_BAND_M,
                f(s.settling_s)
            );
        }
    }
    if let Some(t) = &trace {
        let mut figures = figures_or_error(plots::flight_svgs(kind, &t.rows, &spec.params))?;
        let arming =
            plots::arming_svg(kind, &r.arming, spec.duration_s).map(|f| f.into_iter().collect());
        figures.splice(1..1, figures_or_error(arming)?);
        if let Some(dir) = &a.flight.plots {
            write_plots(dir, || Ok(plots::write_figures(dir, &figures)?))?;
        }
        if let (Some(file), Some(path)) = (report_file, &a.flight.report) {
            let flown = review::Flown {
                spec,
                result: &r,
                figures: &figures,
            };
            save_page(file, &review::flight_page(&flown), path)?;
        }
    }
    Ok(report::passed(spec, &r))
}

/// `pil`: `run` against the firmware elsewhere.
pub(crate) fn pil(a: &PilArgs, out: &mut dyn Write) -> Result<bool, CliError> {
    if a.run.rc.is_some() {
        return Err(flag_error(
            "--rc",
            "the pilot's script flies in process (`run --rc`): the wire carries no receiver \
             channels"
                .into(),
        ));
    }
    let spec = flight_spec(&a.run.flight, a.run.flight.controller)?;
    let faults = match &a.wire_faults {
        Some(s) => {
            crate::wire::pil::WireFaults::parse(s).map_err(|m| flag_error("--wire-faults", m))?
        }
        None => crate::wire::pil::WireFaults::default(),
    };
    let mut remote = if a.child {
        let args = ChildArgs {
            flight: a.run.flight.clone(),
            controller: a.run.flight.controller,
        };
        crate::wire::pil::Remote::child(&args, &spec, faults, !a.compact)
    } else if let Some(path) = &a.serial {
        crate::wire::pil::Remote::serial(path, a.baud, &spec, faults, !a.compact)
    } else {
        crate::wire::pil::Remote::qemu(a.image.as_deref(), &spec, faults, !a.compact)
    }
    .map_err(CliError::Sim)?;
    run_spec(&a.run, &spec, Some(&mut remote), out)
}

pub(crate) fn compare(
    a: &FlightArgs,
    against: ControllerKind,
    out: &mut dyn Write,
) -> Result<bool, CliError> {
    if against == a.controller {
        return Err(flag_error(
            "--against",
            format!("the same controller as `--controller {}`", against.name()),
        ));
    }
    let sb = flight_spec(a, a.controller)?;
    let sp = flight_spec(a, against)?;
    let (kb, kp) = (a.controller.name(), against.name());
    check_plot_dir(&a.plots)?;
    let report_file = open_report(&a.report)?;
    let ticks = (sb.duration_s * sb.rate_hz).round() as u64;
    let dt = 1.0 / sb.rate_hz;
    let drawn = a.plots.is_some() || report_file.is_some();
    let mut tb = drawn.then(|| Trace::new(ticks, 5000));
    let mut tp = drawn.then(|| Trace::new(ticks, 5000));
    let (mut hb, mut hp) = (IaeHistory::new(dt), IaeHistory::new(dt));
    let (rb, wb) = fly_observed(&sb, &mut hb, tb.as_mut(), kb)?;
    let (rp, wp) = fly_observed(&sp, &mut hp, tp.as_mut(), kp)?;
    let side_b = report::Side {
        spec: &sb,
        result: &rb,
        history: &hb,
    };
    let side_p = report::Side {
        spec: &sp,
        result: &rp,
        history: &hp,
    };
    let table = report::compare_table(side_b, side_p);
    if a.json {
        let _ = writeln!(out, "{}", report::compare_json(side_b, side_p, wb, wp));
    } else {
        let _ = write!(out, "{table}");
    }
    if let (Some(tb), Some(tp)) = (&tb, &tp) {
        let fb = figures_or_error(plots::flight_svgs(kb, &tb.rows, &sb.params))?;
        let fp = figures_or_error(plots::flight_svgs(kp, &tp.rows, &sp.params))?;
        let names = [kb.to_uppercase(), kp.to_uppercase()];
        let fc = figures_or_error(plots::compare_svgs(
            &tb.rows,
            &tp.rows,
            [&names[0], &names[1]],
        ))?;
        if let Some(dir) = &a.plots {
            write_plots(dir, || {
                let all: Vec<_> = fb.iter().chain(&fp).chain(&fc).cloned().collect();
                Ok(plots::write_figures(dir, &all)?)
            })?;
        }
        if let (Some(file), Some(path)) = (report_file, &a.report) {
            let b = review::Flown {
                spec: &sb,
                result: &rb,
                figures: &fb,
            };
            let p = review::Flown {
                spec: &sp,
                result: &rp,
                figures: &fp,
            };
            save_page(file, &review::compare_page(&b, &p, &table, &fc), path)?;
        }
    }
    // The comparison passes when the first side's flight does; the second is shown, not judged.
    Ok(report::passed(&sb, &rb))
}

/// Fly with progress, handing every row to `obs` and, when plotting, to the trace.
pub(crate) fn fly_observed(
    spec: &FlightSpec,
    obs: &mut dyn Observer,
    trace: Option<&mut Trace>,
    label: &str,
) -> Result<(FlightResult, f64), CliError> {
    let mut progress = Progress::new(label);
    let t0 = Instant::now();
    let mut no_trace = ();
    let trace: &mut dyn Observer = match trace {
        Some(t) => t,
        None => &mut no_trace,
    };
    let r = sim::fly(spec, &mut (obs, trace), &mut |d, t| progress.update(d, t))
        .map_err(CliError::Sim)?;
    progress.finish();
    Ok((r, t0.elapsed().as_secs_f64()))
}
