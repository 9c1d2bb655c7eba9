//! Bad input and faults, through the binary: every class gets a clear error and a non-zero
//! exit, never a panic, a runaway allocation, a partial output file or a leftover temporary.
//! docs/stability.md lists the limits these tests hold the tool to.

mod common;

use common::{bin, fixedpipe as run, stderr};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn scratch(name: &str) -> PathBuf {
    common::scratch(&format!("bad-{name}"))
}

/// Exit 2 with `needle` in the message, no panic.
fn refused(o: &Output, needle: &str) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "exit {:?}: {e}", o.status);
    assert!(e.contains(needle), "expected `{needle}` in: {e}");
    assert!(!e.contains("panicked"), "{e}");
}

/// Names in `dir` that are fixedpipe temporaries.
fn temporaries(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".fixedpipe-"))
        .collect()
}

const SMALL: &str = "image a = new 8 8 color 0.25 0.5 0.75 1\nsave a \"a.png\"\n";

#[test]
fn sources_over_the_size_cap_are_refused_without_reading_them() {
    let d = scratch("source");
    let start = Instant::now();
    let o = run(&["check", "/dev/zero"], &d);
    refused(&o, "larger than the limit of 1048576 bytes");
    std::fs::write(d.join("u.pipe"), "use \"/dev/zero\"\n").unwrap();
    let o = run(&["check", "u.pipe"], &d);
    refused(&o, "larger than the limit");
    // A scene file is capped too.
    let o = run(&["check", "u.pipe", "--scene", "/dev/zero"], &d);
    refused(&o, "larger than the limit");
    assert!(start.elapsed() < Duration::from_secs(20));
}

#[test]
fn long_expressions_are_refused_at_their_operator_and_the_limit_itself_compiles() {
    let d = scratch("expr");
    let at_limit = format!("let x = {}\nreport x = x\n", vec!["1"; 100_001].join("+"));
    std::fs::write(d.join("ok.pipe"), &at_limit).unwrap();
    let o = run(&["run", "ok.pipe", "--reports"], &d);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("x = 100001"));
    // 500 000 terms once overflowed the compiler's stack.
    let over = format!("let x = {}\n", vec!["1"; 500_000].join("+"));
    std::fs::write(d.join("long.pipe"), &over).unwrap();
    let o = run(&["check", "long.pipe"], &d);
    refused(&o, "expression too long (more than 100000 operators");
    let e = stderr(&o);
    // Located at the first operator past the limit, and the line is shown as a short window.
    assert!(e.contains("long.pipe:1:200010"), "{e}");
    assert!(e.lines().all(|l| l.chars().count() < 120), "{e}");
}

#[test]
fn the_memory_budget_refuses_before_allocating() {
    let d = scratch("budget");
    std::fs::write(
        d.join("big.pipe"),
        "image a = new 16384 16384 color 0.5 0.5 0.5 1\nsave a \"a.png\"\n",
    )
    .unwrap();
    // The limits raised past the default: the budget still holds (exit 2, before any work).
    let o = run(
        &[
            "run",
            "big.pipe",
            "--precision",
            "ideal,maxside=65536,maxpixels=268435456,maxmem=1G",
        ],
        &d,
    );
    refused(&o, "image a needs 8.0 GiB more");
    assert!(stderr(&o).contains("big.pipe:1:1"), "{}", stderr(&o));
    // An image of 2048² in gl8 is 32 MiB (four 16-bit samples a pixel): eight fit a 256 MiB
    // budget, the ninth does not; all ten fit 512 MiB.
    let ten: String = (0..10)
        .map(|k| format!("image a{k} = new 2048 2048\n"))
        .collect();
    std::fs::write(d.join("ten.pipe"), &ten).unwrap();
    let o = run(&["run", "ten.pipe", "--precision", "gl8,maxmem=256M"], &d);
    refused(&o, "image a8 needs 32.0 MiB more, 288.0 MiB in all");
    let o = run(&["run", "ten.pipe", "--precision", "gl8,maxmem=512M"], &d);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(&["run", "ten.pipe", "--precision", "gl8,maxmem=lots"], &d);
    refused(&o, "maxmem=lots");
}

/// A PNG whose header claims `w`×`h` pixels and holds no pixel data: what a decompression
/// bomb looks like to a header check.
fn png_header(w: u32, h: u32) -> Vec<u8> {
    fn crc(bytes: &[u8]) -> u32 {
        let mut c = 0xffff_ffffu32;
        for &b in bytes {
            c ^= b as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0xedb8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
        }
        !c
    }
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut chunk = |kind: &[u8], data: &[u8]| {
        out.extend((data.len() as u32).to_be_bytes());
        let mut body = kind.to_vec();
        body.extend(data);
        out.extend(&body);
        out.extend(crc(&body).to_be_bytes());
    };
    let mut ihdr = Vec::new();
    ihdr.extend(w.to_be_bytes());
    ihdr.extend(h.to_be_bytes());
    ihdr.extend([8, 6, 0, 0, 0]); // 8-bit RGBA
    chunk(b"IHDR", &ihdr);
    chunk(b"IDAT", &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01]); // an empty zlib stream
    chunk(b"IEND", &[]);
    out
}

#[test]
fn compare_and_load_hold_images_to_the_size_limits() {
    let d = scratch("compare");
    std::fs::write(d.join("huge.png"), png_header(4096, 4097)).unwrap();
    std::fs::write(d.join("wide.png"), png_header(100_000, 1)).unwrap();
    let o = run(&["run", "-p", "gl8"], &d);
    assert_eq!(o.status.code(), Some(2)); // (no program: clap's usage error)
    std::fs::write(d.join("p.pipe"), SMALL).unwrap();
    assert!(run(&["run", "p.pipe"], &d).status.success());
    let o = run(
        &["compare", "huge.png", "a.png", "--picture", "pic.png"],
        &d,
    );
    refused(
        &o,
        "4096×4097 = 16781312 pixels, over the limit of 16777216",
    );
    assert!(!d.join("pic.png").exists());
    let o = run(&["compare", "a.png", "wide.png"], &d);
    refused(&o, "over the largest side of 8192");
    std::fs::write(
        d.join("l.pipe"),
        "image a = load \"huge.png\"\nsave a \"b.png\"\n",
    )
    .unwrap();
    let o = run(&["run", "l.pipe"], &d);
    assert_ne!(o.status.code(), Some(0));
    assert!(
        stderr(&o).contains("over the limit of 16777216"),
        "{}",
        stderr(&o)
    );
    assert!(!d.join("b.png").exists());
}

#[test]
fn unsupported_output_types_are_refused_before_any_work() {
    let d = scratch("types");
    std::fs::write(d.join("p.pipe"), SMALL).unwrap();
    for (args, needle) in [
        (vec!["run", "p.pipe", "-o", "x.jpg"], "does not write .jpg"),
        (
            vec!["run", "p.pipe", "-o", "x.bmp"],
            "unknown image extension .bmp",
        ),
        (vec!["run", "p.pipe", "-o", "x"], "no extension"),
        (
            vec!["run", "p.pipe", "-o", "x.gif"],
            "needs --frames N with N ≥ 2",
        ),
        (
            vec!["reference", "--out", "r.txt"],
            "unknown image extension .txt",
        ),
        (
            vec!["compare", "a.png", "a.png", "--picture", "p.jpg"],
            "does not write .jpg",
        ),
    ] {
        let o = run(&args, &d);
        refused(&o, needle);
    }
    // In the program itself: a located compile error.
    std::fs::write(d.join("j.pipe"), "image a = new 2 2\nsave a \"a.jpeg\"\n").unwrap();
    let o = run(&["check", "j.pipe"], &d);
    refused(&o, "j.pipe:2:8");
    let left: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !n.ends_with(".pipe"))
        .collect();
    assert!(
        left.is_empty(),
        "files written by refused commands: {left:?}"
    );
}

#[test]
fn flag_errors_name_the_flag_not_a_program_line() {
    let d = scratch("flags");
    std::fs::write(d.join("p.pipe"), format!("param size = 8\n{SMALL}")).unwrap();
    let o = run(&["run", "p.pipe", "--set", "size=abc"], &d);
    refused(&o, "--set size=abc: the value must be a number or a list");
    let o = run(&["run", "p.pipe", "--set", "sise=3"], &d);
    refused(&o, "--set sise=3: the program has no param or input `sise`");
    assert!(!stderr(&o).contains("-->"), "{}", stderr(&o));
    assert!(stderr(&o).contains("did you mean `size`?"));
    let o = run(&["run", "p.pipe", "--frames", "3"], &d);
    refused(
        &o,
        "--frames (it sets `t` each frame): the program has no param or input `t`",
    );
    let o = run(&["run", "p.pipe", "--frames", "100001"], &d);
    refused(&o, "--frames 100001 is over the limit of 100000 frames");
    // Long offending text is quoted short; tiny numbers print compactly.
    let long = format!("size={}", "9".repeat(10_000));
    let o = run(&["run", "p.pipe", "--set", &long], &d);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).len() < 600, "{}", stderr(&o));
    std::fs::write(d.join("tiny.pipe"), "image a = new 1e-300 1\n").unwrap();
    let o = run(&["check", "tiny.pipe"], &d);
    refused(&o, "got 1e-300");
}

/// A GIF of enough frames to be interrupted, on a program with an input `t`.
fn animation(d: &Path) -> PathBuf {
    let p = d.join("anim.pipe");
    std::fs::write(
        &p,
        "input t = 0\nimage a = noise 256 256 seed 3\nimage b = new 256 256\ntarget b\n\
         kernel k = kernel 7 7 rgba { 1 / 49 }\nconvolution_filter convolution_2d k\n\
         enable convolution_2d\nfor i in 0..6 { draw a }\nsave b \"b.png\"\n",
    )
    .unwrap();
    p
}

#[cfg(unix)]
fn kill(pid: u32, sig: &str) {
    Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .unwrap();
}

/// A 2000-frame GIF run of `prog` in `d`, returned once its temporary exists (frames are
/// being written).
#[cfg(unix)]
fn writing_gif(d: &Path, prog: &Path) -> std::process::Child {
    let child = bin()
        .args([
            "run",
            prog.to_str().unwrap(),
            "--frames",
            "2000",
            "-o",
            "x.gif",
        ])
        .current_dir(d)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while temporaries(d).is_empty() && start.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(!temporaries(d).is_empty(), "the run never started writing");
    child
}

#[cfg(unix)]
#[test]
fn an_interrupted_run_leaves_no_file_and_no_temporary() {
    let d = scratch("signal");
    let prog = animation(&d);
    std::fs::write(d.join("x.gif"), "old").unwrap();
    for sig in ["-INT", "-TERM"] {
        let mut child = writing_gif(&d, &prog);
        std::thread::sleep(Duration::from_millis(300));
        kill(child.id(), sig);
        let status = child.wait().unwrap();
        assert_eq!(status.code(), Some(130), "{sig}: {status:?}");
        assert!(temporaries(&d).is_empty(), "{sig}: {:?}", temporaries(&d));
        assert_eq!(std::fs::read_to_string(d.join("x.gif")).unwrap(), "old");
    }
    // SIGKILL cannot be cleaned up after: the next run that writes x.gif removes it.
    let mut child = writing_gif(&d, &prog);
    kill(child.id(), "-KILL");
    child.wait().unwrap();
    assert_eq!(temporaries(&d).len(), 1);
    let o = run(
        &[
            "run",
            prog.to_str().unwrap(),
            "--frames",
            "2",
            "-o",
            "x.gif",
        ],
        &d,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(temporaries(&d).is_empty(), "{:?}", temporaries(&d));
    let gif = std::fs::read(d.join("x.gif")).unwrap();
    assert!(
        gif.starts_with(b"GIF89a") && gif.ends_with(&[0x3b]),
        "a whole GIF"
    );
}

const STUDY_PROGRAM: &str = "param size = 48\nimage a = noise size size seed 2\nimage fb = new size size\n\
    target fb\ntable sq = table 256 rgba { x * x }\ncolor_table color_table sq\nenable color_table\n\
    stage \"square\" { draw a }\n\
    save fb \"out.png\"\n";

fn study(d: &Path, profiles: &str) -> std::process::Child {
    bin()
        .args([
            "study",
            "s.pipe",
            "--profiles",
            profiles,
            "--runs",
            "1",
            "--out",
            "out",
        ])
        .current_dir(d)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

#[cfg(unix)]
#[test]
fn a_killed_study_leaves_the_previous_study_whole() {
    let d = scratch("study");
    std::fs::write(d.join("s.pipe"), STUDY_PROGRAM).unwrap();
    let o = study(&d, "gl8,ideal").wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let out = d.join("out");
    let snapshot = |dir: &Path| -> Vec<(String, Vec<u8>)> {
        let mut v: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .flatten()
            .filter(|e| e.path().is_file())
            .map(|e| {
                (
                    e.file_name().to_string_lossy().into_owned(),
                    std::fs::read(e.path()).unwrap(),
                )
            })
            .collect();
        v.sort();
        v
    };
    let old = snapshot(&out);
    assert!(old.len() >= 3 && old.iter().all(|(_, b)| !b.is_empty()));
    // Killed (SIGKILL: no clean-up) as soon as it starts writing its set.
    let mut child = study(&d, "gl8,gl12,ideal");
    let start = Instant::now();
    while temporaries(&out).is_empty() && start.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(2));
    }
    kill(child.id(), "-KILL");
    child.wait().unwrap();
    assert_eq!(snapshot(&out), old, "the previous study changed");
    // The next study replaces the set whole and removes the dead run's temporary directory.
    let o = study(&d, "gl8,gl12,ideal").wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(temporaries(&out).is_empty(), "{:?}", temporaries(&out));
    let new = snapshot(&out);
    let csv = |s: &[(String, Vec<u8>)]| {
        String::from_utf8(s.iter().find(|(n, _)| n == "study.csv").unwrap().1.clone()).unwrap()
    };
    assert_eq!(csv(&new).lines().count(), 4, "{}", csv(&new));
    assert_eq!(csv(&old).lines().count(), 3);
}

/// A full disk: a small tmpfs where the machine allows mounting one (root on Linux), else the
/// test says it was skipped.
#[cfg(target_os = "linux")]
#[test]
fn a_full_disk_leaves_the_old_file_and_no_partial_one() {
    let d = scratch("full");
    let mnt = d.join("mnt");
    std::fs::create_dir_all(&mnt).unwrap();
    let mounted = Command::new("mount")
        .args([
            "-t",
            "tmpfs",
            "-o",
            "size=256k",
            "tmpfs",
            mnt.to_str().unwrap(),
        ])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !mounted {
        eprintln!(
            "SKIPPED a_full_disk_leaves_the_old_file_and_no_partial_one: cannot mount a tmpfs here"
        );
        return;
    }
    struct Unmount<'a>(&'a Path);
    impl Drop for Unmount<'_> {
        fn drop(&mut self) {
            let _ = Command::new("umount").arg(self.0).status();
        }
    }
    let _guard = Unmount(&mnt);
    std::fs::write(mnt.join("x.png"), "old").unwrap();
    // 512² of 16-bit noise does not compress: about 2 MB, eight times the disk.
    std::fs::write(
        d.join("n.pipe"),
        "image a = noise 512 512 seed 1\nsave a \"n.png\" bits 16\n",
    )
    .unwrap();
    let target = mnt.join("x.png");
    let o = run(
        &[
            "run",
            "n.pipe",
            "-p",
            "gl16",
            "-o",
            target.to_str().unwrap(),
        ],
        &d,
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("No space left"), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(&target).unwrap(), "old");
    assert!(temporaries(&mnt).is_empty(), "{:?}", temporaries(&mnt));
    // The GIF path and the study's set path too.
    let prog = animation(&d);
    let gif = mnt.join("a.gif");
    let o = run(
        &[
            "run",
            prog.to_str().unwrap(),
            "--frames",
            "40",
            "-o",
            gif.to_str().unwrap(),
        ],
        &d,
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(!gif.exists());
    assert!(temporaries(&mnt).is_empty(), "{:?}", temporaries(&mnt));
}
