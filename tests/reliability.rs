//! What a run keeps when things go wrong around it (issue: corrupted snapshots, output that
//! cannot be written, interrupted runs, panics in worker threads).

use fibersph::output::snapshot::{list_snapshots, Snapshot};
use rand::Rng;

/// A small run's snapshots: the squeeze (walls, fibers) at t = 0 and its end.
fn squeeze_snapshots(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let scene = fibersph::scene::load(
        "squeeze-flow",
        &[
            "squeeze.h0_over_h=1.001".into(),
            "time.mass_scaling=1000.0".into(),
        ],
    )
    .unwrap();
    fibersph::sim::run(
        &scene,
        &fibersph::sim::RunOptions {
            out: Some(dir.to_path_buf()),
            ..Default::default()
        },
    )
    .unwrap();
    list_snapshots(dir).into_iter().map(|(_, p)| p).collect()
}

/// One bit flipped at each of 3,000 seeded random places of a snapshot (with walls and
/// fibers): the file either reads back the same snapshot (the bit was in padding or unused
/// space of the file) or is a named snapshot error, never a panic and never a snapshot with
/// other values. Flips inside datasets name the dataset (its Fletcher32 checksum).
#[test]
fn a_flipped_bit_anywhere_in_a_snapshot_is_a_named_error_or_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let path = squeeze_snapshots(dir.path()).pop().unwrap();
    let good = std::fs::read(&path).unwrap();
    let reference = format!("{:?}", Snapshot::read(&path).unwrap());
    let bad_path = dir.path().join("mutated.h5");
    let mut r = crate::common::rng(18);
    let (mut same, mut named, mut dataset) = (0, 0, 0);
    let mut silent = Vec::new();
    for _ in 0..3000 {
        let at = r.random_range(0..good.len());
        let bit = r.random_range(0..8);
        let mut b = good.clone();
        b[at] ^= 1 << bit;
        std::fs::write(&bad_path, &b).unwrap();
        let read = std::panic::catch_unwind(|| Snapshot::read(&bad_path))
            .unwrap_or_else(|_| panic!("byte {at} bit {bit}: the reader panicked"));
        match read {
            Ok(s) if format!("{s:?}") == reference => same += 1,
            Ok(s) => {
                let got = format!("{s:?}");
                let k = got
                    .bytes()
                    .zip(reference.bytes())
                    .position(|(a, b)| a != b)
                    .unwrap_or(0);
                eprintln!(
                    "byte {at}: {}",
                    &got[k.saturating_sub(80)..(k + 40).min(got.len())]
                );
                silent.push(at)
            }
            Err(e) => {
                let m = e.to_string();
                assert_eq!(e.exit_code(), 2, "{m}");
                assert!(m.contains("mutated.h5"), "{m}");
                named += 1;
                if m.contains("dataset `/") {
                    dataset += 1;
                }
            }
        }
    }
    eprintln!(
        "{} bytes: {same} flips changed nothing, {named} named errors ({dataset} naming a dataset), {} silent",
        good.len(),
        silent.len()
    );
    assert!(
        silent.is_empty(),
        "flips read as other values at bytes {silent:?}"
    );
}

/// A snapshot with a flipped bit inside `/particles/position` stops `run --restart`,
/// `export vtk`, `export points` and `report` with exit status 2 and an error that names the
/// file and the dataset.
#[test]
fn a_corrupted_snapshot_is_refused_by_restart_export_and_report_naming_the_dataset() {
    use crate::common::{fibersph, stderr};
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let snaps = squeeze_snapshots(&run);
    let last = snaps.last().unwrap().clone();
    let good = std::fs::read(&last).unwrap();
    // A flip the reader traces to the positions (found by trying seeded random places).
    let mut r = crate::common::rng(5);
    let probe = dir.path().join("probe.h5");
    let bad = (0..5000)
        .find_map(|_| {
            let mut b = good.clone();
            b[r.random_range(0..good.len())] ^= 1 << r.random_range(0..8);
            std::fs::write(&probe, &b).unwrap();
            match Snapshot::read(&probe) {
                Err(e) if e.to_string().contains("dataset `/particles/position`") => Some(b),
                _ => None,
            }
        })
        .expect("a flip inside the positions");
    std::fs::write(&last, &bad).unwrap();
    let at = dir.path().join("at.csv");
    std::fs::write(&at, "x,y,z\n0,0,0.001\n").unwrap();
    let (run_s, last_s, at_s) = (
        run.to_str().unwrap(),
        last.to_str().unwrap(),
        at.to_str().unwrap(),
    );
    let out2 = dir.path().join("again");
    for args in [
        vec![
            "run",
            "squeeze-flow",
            "--set",
            "squeeze.h0_over_h=1.001",
            "--set",
            "time.mass_scaling=1000.0",
            "--quiet",
            "--restart",
            last_s,
            "--out",
            out2.to_str().unwrap(),
        ],
        vec!["export", "vtk", run_s],
        vec!["export", "points", run_s, "--at", at_s],
        vec!["report", run_s],
    ] {
        let o = fibersph(&args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(
            e.contains("dataset `/particles/position`")
                && e.contains(".h5")
                && !e.contains("panicked"),
            "{args:?}: {e}"
        );
    }
}

/// A panic in a worker thread of a pass (injected with `FIBERSPH_INJECT_PANIC=PASS:STEP`)
/// stops the run with exit status 1 and an error naming the step and the pass; the snapshots
/// written before it stay readable (none is written from the broken state), history.csv holds
/// the rows so far, and the run restarts from its last snapshot to the end.
#[test]
fn a_panic_in_a_worker_thread_is_a_named_error_and_keeps_the_last_good_snapshot() {
    use crate::common::stderr;
    // A short squeeze on two threads into `out`, with the fault `fault` (and `extra` arguments).
    let run = |out: &std::path::Path, fault: &str, extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_fibersph"))
            .args([
                "run",
                "squeeze-flow",
                "--set",
                "squeeze.h0_over_h=1.01",
                "--set",
                "time.mass_scaling=1000.0",
                "--threads",
                "2",
                "--quiet",
                "--out",
                out.to_str().unwrap(),
            ])
            .args(extra)
            .env("FIBERSPH_INJECT_PANIC", fault)
            // With RUST_BACKTRACE set the default hook prints its text and a backtrace too.
            .env_remove("RUST_BACKTRACE")
            .output()
            .unwrap()
    };
    for pass in ["forces", "material"] {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("run");
        let o = run(&out, &format!("{pass}:6"), &[]);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{pass}: {e}");
        assert!(
            e.contains("internal error at step 6") && e.contains(&format!("in the {pass} pass")),
            "{pass}: {e}"
        );
        assert!(e.contains("injected fault"), "{e}");
        // The named error alone, with where the panic happened; not the default hook's text.
        assert!(!e.contains("panicked at") && e.contains("(at src/"), "{e}");
        // Snapshots 0 … 5 (one a step here), all readable, the last at step 5.
        let snaps = list_snapshots(&out);
        assert!(!snaps.is_empty());
        for (_, p) in &snaps {
            Snapshot::read(p).unwrap_or_else(|e| panic!("{e}"));
        }
        let (_, last) = snaps.last().unwrap().clone();
        assert_eq!(Snapshot::read(&last).unwrap().step, 5, "{pass}");
        let mut r = csv::Reader::from_path(out.join("history.csv")).unwrap();
        let rows: Vec<_> = r.records().map(|x| x.unwrap()).collect();
        assert!(!rows.is_empty());
        let o = run(&out, "none:0", &["--restart", last.to_str().unwrap()]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    // Panics outside the step, on the run's own thread: half-way through writing the snapshot
    // of step 3, and at the end of the run (after its last step, once history.csv is written,
    // before the metrics). Exit status
    // 1 and a named error; the snapshots before stay readable, the half-written one's
    // temporary file is removed, and history.csv holds the rows so far (all of them at the
    // end; no summary.json is written then).
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole");
    assert!(run(&whole, "none:0", &[]).status.success());
    let steps = crate::common::summary(&whole)["steps"].as_u64().unwrap();
    let (_, all_rows) = assert_kept_whole(&whole);
    for (fault, says, snapshots) in [
        (
            "snapshot:3".to_string(),
            "internal error at step 3 (t = ".to_string(),
            3,
        ),
        (
            format!("finish:{steps}"),
            format!("internal error at the end of the run (step {steps}, t = "),
            list_snapshots(&whole).len(),
        ),
    ] {
        let out = dir.path().join(fault.replace(':', "-"));
        let o = run(&out, &fault, &[]);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{fault}: {e}");
        assert!(
            e.contains(&says)
                && e.contains("injected fault")
                && e.contains("(at src/")
                && e.contains("please report this")
                && !e.contains("panicked at"),
            "{fault}: {e}"
        );
        let (kept, rows) = assert_kept_whole(&out);
        assert_eq!(kept, snapshots, "{fault}: the snapshots before");
        if fault.starts_with("finish") {
            assert_eq!(rows, all_rows, "{fault}: the whole history");
            assert!(!out.join("summary.json").exists());
        } else {
            // Rows at steps 0 to 3, the step whose snapshot failed included (a row a step in a
            // run this short).
            assert_eq!(rows, 4, "{fault}: the rows so far");
        }
    }
}

/// SIGTERM and SIGINT stop a run before its next list rebuild: it writes a last snapshot, its
/// history and a summary naming the signal, and exits with 128 + the signal; restarting from
/// that snapshot ends in the uninterrupted run's final state bit for bit, with its whole
/// history.csv but for the solves' wall time (the signal comes at a moment the test does not
/// choose). Here the explicit
/// squeeze with its prescribed plunger; `signals_stop_the_implicit_step_and_force_control_bitwise`
/// (long tier) the implicit step and a force-controlled plunger.
#[test]
fn a_signal_stops_a_run_with_a_snapshot_that_restarts_it_bitwise() {
    use crate::common::whole_run_mass_scaling;
    // Some 50 steps past a third of the snapshots (about 3 ms a step here, a snapshot every
    // 60 steps, about 1,150 steps to h0/h = 1.05).
    let sets = [
        "squeeze.h0_over_h=1.05".to_string(),
        "output.snapshot_interval=0.01".into(),
        whole_run_mass_scaling("squeeze-flow"),
    ];
    signal_stop_restarts_bitwise("squeeze-flow", &sets, 3, 150, 40);
}

/// As `a_signal_stops_a_run_with_a_snapshot_that_restarts_it_bitwise`, for the implicit step
/// (its Krylov solve warm-started from the state, the step that grows from the explicit one)
/// and for a plunger under force control (its speed and travel are state the lists are built
/// from).
#[test]
#[ignore = "long tier"]
fn signals_stop_the_implicit_step_and_force_control_bitwise() {
    // The implicit squeeze to h0/h = 1.5: 34 steps of about 0.1 s here, a snapshot every
    // 0.25 s (about 4 steps): the signal comes one to three steps past the third snapshot, some
    // 19 steps before the end.
    let sets = [
        "squeeze.h0_over_h=1.5".to_string(),
        "output.snapshot_interval=0.25".into(),
        "time.integrator=\"implicit\"".into(),
    ];
    signal_stop_restarts_bitwise("squeeze-flow", &sets, 2, 100, 40);
    // The explicit squeeze with its plunger holding 0.5 mN (the prescribed 1 mm/s needs about
    // 1 mN here), so that it runs below its 1 mm/s top speed, under control (by hand: within
    // 0.2% of the target from t = 0.04 s on).
    let dir = tempfile::tempdir().unwrap();
    let b = fibersph::scene::builtin::find("squeeze-flow").unwrap();
    let mut t: toml::Table = toml::from_str(b.text).unwrap();
    t.remove("squeeze");
    t.remove("reference");
    let walls = t["walls"].as_array_mut().unwrap();
    let plunger = walls
        .iter_mut()
        .map(|w| w.as_table_mut().unwrap())
        .find(|w| w.get("name").and_then(|n| n.as_str()) == Some("plunger"))
        .expect("squeeze-flow has a moving plate");
    plunger.remove("velocity");
    plunger.insert(
        "force".into(),
        toml::Value::Table(
            toml::from_str("axis = [0.0, 0.0, -1.0]\ntarget = 5e-4\nmax_speed = 1e-3").unwrap(),
        ),
    );
    t["time"]
        .as_table_mut()
        .unwrap()
        .insert("end".into(), 0.3.into());
    let path = dir.path().join("force.toml");
    std::fs::write(&path, toml::to_string(&t).unwrap()).unwrap();
    let sets = [
        "output.snapshot_interval=0.01".to_string(),
        crate::common::whole_run_mass_scaling("squeeze-flow"),
    ];
    let history = signal_stop_restarts_bitwise(path.to_str().unwrap(), &sets, 3, 150, 40);
    // Under control: the plunger's reaction holds the target at the end (measured 0.01% off).
    let mut r = csv::Reader::from_reader(history.as_bytes());
    let column = r
        .headers()
        .unwrap()
        .iter()
        .position(|h| h == "plunger_fz")
        .unwrap();
    let last: f64 = r.records().last().unwrap().unwrap()[column]
        .parse()
        .unwrap();
    assert!(
        (last - 5e-4).abs() < 0.02 * 5e-4,
        "the plunger's force {last} N"
    );
}

/// Runs `scene` with `sets` to its end, then again, stopped by SIGTERM and by SIGINT `delay`
/// ms (plus `retry` ms a retry) after the run has written `1/fraction` of the uninterrupted
/// run's snapshots, and checks the exit status, the message, the summary and that the restart
/// from the stop snapshot ends bit for bit in the uninterrupted run's state and history. A
/// signal that lands on a scheduled snapshot's step stops there, which restarts bitwise by the
/// older path: tried again `retry` ms later, up to five times (and a run that ended before the
/// signal came, again with half the delay). Returns the uninterrupted run's history.csv.
fn signal_stop_restarts_bitwise(
    scene: &str,
    sets: &[String],
    fraction: usize,
    delay: u64,
    retry: u64,
) -> String {
    use crate::common::{stderr, summary};
    use std::process::Command;
    let base = tempfile::tempdir().unwrap();
    let args = |out: &std::path::Path| -> Vec<String> {
        let mut a: Vec<String> = vec!["run".into(), scene.into()];
        for s in sets {
            a.extend(["--set".to_string(), s.clone()]);
        }
        a.extend(["--quiet", "--no-report", "--threads", "2", "--out"].map(String::from));
        a.push(out.to_str().unwrap().into());
        a
    };
    let full = base.path().join("full");
    let o = Command::new(env!("CARGO_BIN_EXE_fibersph"))
        .args(args(&full))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let total = list_snapshots(&full).len();
    let end = Snapshot::read(&list_snapshots(&full).pop().unwrap().1)
        .unwrap()
        .time;
    for (signal, name) in [(libc::SIGTERM, "SIGTERM"), (libc::SIGINT, "SIGINT")] {
        let mut wait = delay;
        for attempt in 0..6 {
            let cut = base.path().join(format!("{name}-{attempt}"));
            let child = Command::new(env!("CARGO_BIN_EXE_fibersph"))
                .args(args(&cut))
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap();
            let deadline = std::time::Instant::now() + std::time::Duration::from_secs(600);
            while list_snapshots(&cut).len() < (total / fraction).max(1) {
                assert!(std::time::Instant::now() < deadline, "no progress");
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            std::thread::sleep(std::time::Duration::from_millis(wait));
            // SAFETY: kill(2) on the child's pid, which the test owns and has not reaped.
            assert_eq!(unsafe { libc::kill(child.id() as i32, signal) }, 0);
            let o = child.wait_with_output().unwrap();
            let e = stderr(&o);
            // On a machine fast enough to end the run first: again, sooner.
            if o.status.success() && attempt < 5 {
                wait /= 2;
                continue;
            }
            assert_eq!(
                o.status.code(),
                Some(128 + signal),
                "{scene} {name} (a success: the run ended before every signal): {e}"
            );
            assert!(
                e.contains(&format!("stopped by {name}")) && e.contains("bit for bit"),
                "{scene} {name}: {e}"
            );
            let s = summary(&cut);
            assert_eq!(s["stopped_by"], name);
            let (_, last) = list_snapshots(&cut).pop().unwrap();
            assert_eq!(s["last_snapshot"], last.to_str().unwrap());
            let stopped = Snapshot::read(&last).unwrap();
            assert!(stopped.time < end, "{scene} {name}: stopped before the end");
            if stopped.build.is_none() && attempt < 5 {
                wait += retry;
                continue;
            }
            assert!(
                stopped.build.is_some(),
                "{scene} {name}: stopped off the schedule"
            );
            crate::common::assert_restart_ends_as(
                &args(&cut),
                &cut,
                &full,
                &format!("{scene} {name}"),
            );
            assert_eq!(
                history_but_wall_time(&full),
                history_but_wall_time(&cut),
                "{scene} {name}: history"
            );
            break;
        }
    }
    std::fs::read_to_string(full.join("history.csv")).unwrap()
}

/// A run folder's history.csv as text, every column but the one that measures wall time
/// (`solve_seconds`, the implicit solves' time).
fn history_but_wall_time(dir: &std::path::Path) -> Vec<String> {
    let mut r = csv::Reader::from_path(dir.join("history.csv")).unwrap();
    let header = r.headers().unwrap().clone();
    let keep: Vec<usize> = (0..header.len())
        .filter(|&i| &header[i] != "solve_seconds")
        .collect();
    let line =
        |rec: &csv::StringRecord| keep.iter().map(|&i| &rec[i]).collect::<Vec<_>>().join(",");
    std::iter::once(line(&header))
        .chain(r.records().map(|x| line(&x.unwrap())))
        .collect()
}

/// A run under a file-size limit (`ulimit -f`, the same failed write as a full disk's, EFBIG
/// instead of ENOSPC) between the sizes of its first and its last snapshot (each holds the
/// history so far, so they grow): it stops mid-run with exit status 1 and an error naming the
/// snapshot it could not write; every snapshot written before is readable, no temporary file
/// is left, and history.csv holds the rows so far as valid CSV. With a limit of 0 bytes
/// (nothing can be written) the run stops at its first snapshot the same way; where the folder
/// is read-only (as root, for the unprivileged user it runs as) the same way; and on a full
/// disk (a tmpfs mounted for the test, where it may mount one), mid-run, the same way.
#[test]
fn output_that_cannot_be_written_stops_the_run_and_keeps_what_was_written() {
    use crate::common::stderr;
    use std::os::unix::process::CommandExt;
    let base = tempfile::tempdir().unwrap();
    let args = |out: &std::path::Path| -> Vec<String> {
        [
            "run",
            "squeeze-flow",
            "--set",
            "squeeze.h0_over_h=1.05",
            "--set",
            "output.snapshot_interval=0.01",
            "--set",
            "time.mass_scaling=1000.0",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ]
        .map(String::from)
        .to_vec()
    };
    let limited = |out: &std::path::Path, bytes: u64| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_fibersph"));
        c.args(args(out));
        // SAFETY: setrlimit(2) in the child between fork and exec, touching no shared state.
        unsafe {
            c.pre_exec(move || {
                let lim = libc::rlimit {
                    rlim_cur: bytes as libc::rlim_t,
                    rlim_max: bytes as libc::rlim_t,
                };
                if libc::setrlimit(libc::RLIMIT_FSIZE, &lim) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        c.output().unwrap()
    };
    let full = base.path().join("full");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_fibersph"))
        .args(args(&full))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let sizes: Vec<u64> = list_snapshots(&full)
        .iter()
        .map(|(_, p)| std::fs::metadata(p).unwrap().len())
        .collect();
    let (first, last) = (sizes[0], *sizes.last().unwrap());
    assert!(last > first + 1000, "the snapshots grow: {sizes:?}");
    let limit = (first + last) / 2;
    let fits = sizes.iter().take_while(|&&s| s <= limit).count();
    assert!(
        fits > 1 && fits < sizes.len(),
        "mid-run: {fits} of {sizes:?}"
    );
    let cut = base.path().join("cut");
    let o = limited(&cut, limit);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains(".h5") && e.contains("File too large"), "{e}");
    let (kept, _) = assert_kept_whole(&cut);
    assert_eq!(kept, fits, "the snapshots that fit the limit: {sizes:?}");
    // Nothing can be written.
    let none = base.path().join("none");
    let o = limited(&none, 0);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains("000000.h5") && e.contains("File too large"),
        "{e}"
    );
    // A read-only folder. Root writes into one regardless, so as root the run is started as
    // the unprivileged user `nobody` (uid and gid 65534), for whom the folder is read-only.
    {
        use std::os::unix::fs::PermissionsExt;
        let root = unsafe { libc::geteuid() } == 0;
        let ro = base.path().join("ro");
        std::fs::create_dir_all(ro.join("snapshots")).unwrap();
        for d in [ro.join("snapshots"), ro.clone()] {
            std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o555)).unwrap();
        }
        // The way in for `nobody`: the temporary folder is the owner's alone.
        std::fs::set_permissions(base.path(), std::fs::Permissions::from_mode(0o711)).unwrap();
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_fibersph"));
        c.args(args(&ro)).current_dir("/");
        if root {
            c.uid(65534).gid(65534);
        }
        // Where root may not change its user (a container without the right), not run.
        match c.output() {
            Err(e) if root => {
                eprintln!("the read-only case runs as `nobody`, which failed here: {e}")
            }
            o => {
                let o = o.unwrap();
                let e = stderr(&o);
                assert_eq!(o.status.code(), Some(1), "{e}");
                assert!(e.contains("Permission denied"), "{e}");
                let mut left = std::fs::read_dir(ro.join("snapshots")).unwrap();
                assert!(left.next().is_none(), "nothing written");
            }
        }
    }
    // A full disk: the output folder on a tmpfs that holds about half the run's snapshots
    // (where the test may mount one: as root with the right to mount, as on the test machines;
    // elsewhere it says so and goes on).
    let disk = base.path().join("disk");
    std::fs::create_dir_all(&disk).unwrap();
    // Room for the snapshots' first half, and for history.csv (the whole run's) and the XDMF
    // index beside them: the run's failed write frees what it took, the history then fits.
    let history_room = std::fs::metadata(full.join("history.csv")).unwrap().len()
        + std::fs::metadata(full.join("fibersph.xdmf")).unwrap().len();
    let half: u64 = sizes[..sizes.len() / 2].iter().sum::<u64>() + history_room;
    let mounted = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", &format!("size={half}"), "tmpfs"])
        .arg(&disk)
        .output()
        .is_ok_and(|o| o.status.success());
    if !mounted {
        eprintln!("the full-disk case needs a tmpfs mount (root): not run here");
        return;
    }
    struct Unmount<'a>(&'a std::path::Path);
    impl Drop for Unmount<'_> {
        fn drop(&mut self) {
            let _ = std::process::Command::new("umount").arg(self.0).status();
        }
    }
    let _unmount = Unmount(&disk);
    let out = disk.join("run");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_fibersph"))
        .args(args(&out))
        .output()
        .unwrap();
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        (e.contains(".h5") || e.contains("fibersph.xdmf")) && e.contains("No space left on device"),
        "{e}"
    );
    // The failed snapshot's temporary file is removed, which leaves room for the history.
    let (kept, _) = assert_kept_whole(&out);
    assert!(
        kept > 0 && kept < sizes.len(),
        "mid-run: {kept} of {}",
        sizes.len()
    );
}

/// Asserts that what a stopped run left in `out` is whole: every snapshot reads, no file is
/// left under a temporary name, and history.csv is valid CSV with at least one row, every row
/// as wide as its header. Returns the numbers of snapshots and of history rows.
fn assert_kept_whole(out: &std::path::Path) -> (usize, usize) {
    let snaps = list_snapshots(out);
    for (_, p) in &snaps {
        Snapshot::read(p).unwrap_or_else(|e| panic!("{e}"));
    }
    let names: Vec<String> = std::fs::read_dir(out.join("snapshots"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.contains(".tmp")), "{names:?}");
    let mut r = csv::Reader::from_path(out.join("history.csv")).unwrap();
    let width = r.headers().unwrap().len();
    let rows: Vec<_> = r.records().map(|x| x.unwrap()).collect();
    assert!(!rows.is_empty() && rows.iter().all(|x| x.len() == width));
    (snaps.len(), rows.len())
}
