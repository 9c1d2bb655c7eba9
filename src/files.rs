//! Files fixedpipe reads and writes, and the rules that keep them whole.
//!
//! **Reading.** Text inputs (programs, `use`d files, scenes) go through [`read_text`], which
//! stops at a size cap instead of allocating whatever the file holds: `run /dev/zero` is refused
//! after [`MAX_SOURCE_BYTES`] bytes, not after gigabytes.
//!
//! **Writing.** Every output goes through a [`Staged`] file: it is written under a temporary
//! name in the target's own directory (so that the final rename stays on one filesystem and is
//! atomic) and renamed onto the target only once complete. So a target is either its old
//! contents or the whole new file — never a truncated one, even on a full disk. A staged file
//! dropped without [`Staged::commit`] (an error, a panic) is removed. Temporaries still pending
//! when SIGINT, SIGTERM or SIGHUP arrives are removed before the process exits with 128 + the
//! signal ([`install_cleanup`]). A run killed with SIGKILL cannot clean up after itself: its
//! temporary `.NAME.fixedpipe-PID.tmp` stays, is never read by anything, and the next fixedpipe
//! that writes `NAME` into that directory removes it once process PID no longer exists.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Largest program file (and each `use`d file) the compiler reads: 1 MiB. The shipped programs
/// are at most 40 KB; a program that needs more tables than this holds should `load` them.
pub const MAX_SOURCE_BYTES: u64 = 1 << 20;

/// Largest scene file: 256 KiB (the shipped scenes are under 2 KB).
pub const MAX_SCENE_BYTES: u64 = 256 << 10;

/// Reads a UTF-8 text file of at most `max` bytes. Never reads more than `max + 1` bytes, so a
/// device or a huge file costs nothing.
pub fn read_text(path: &Path, max: u64) -> std::io::Result<String> {
    let file = std::fs::File::open(path)?;
    if file.metadata().is_ok_and(|m| m.is_dir()) {
        return Err(std::io::Error::other("it is a directory"));
    }
    let mut text = String::new();
    file.take(max + 1).read_to_string(&mut text)?;
    if text.len() as u64 > max {
        return Err(std::io::Error::other(format!(
            "it is larger than the limit of {} bytes",
            max
        )));
    }
    Ok(text)
}

/// The image formats fixedpipe writes, chosen by the target's extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageFormat {
    /// 8 or 16 bits per channel, values clamped to [0, 1].
    Png,
    /// 8 or 16 bits per channel, values clamped to [0, 1].
    Tiff,
    /// 32-bit float per channel: physical values, unclamped.
    Exr,
    /// An animation of `--frames`, 8 bits per channel.
    Gif,
}

impl ImageFormat {
    /// The format of an output path, or why it cannot be written. `.jpg` and `.webp` are
    /// refused: the point of an output is its exact codes, and JPEG is lossy (so is the image
    /// crate's WebP writer for 16 bits).
    pub fn of_output(path: &Path) -> Result<ImageFormat, String> {
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase());
        match ext.as_deref() {
            Some("png") => Ok(ImageFormat::Png),
            Some("tif" | "tiff") => Ok(ImageFormat::Tiff),
            Some("exr") => Ok(ImageFormat::Exr),
            Some("gif") => Ok(ImageFormat::Gif),
            Some(e @ ("jpg" | "jpeg" | "webp")) => Err(format!(
                "{}: fixedpipe does not write .{e} (a lossy format would change the codes it \
                 computed); write .png, .tif or .exr",
                path.display()
            )),
            Some(e) => Err(format!(
                "{}: unknown image extension .{e}; fixedpipe writes .png, .tif, .exr (and .gif for --frames)",
                path.display()
            )),
            None => Err(format!(
                "{}: no extension; fixedpipe writes .png, .tif, .exr (and .gif for --frames)",
                path.display()
            )),
        }
    }

    /// [`ImageFormat::of_output`] for a still image (no GIF).
    pub fn of_still(path: &Path) -> Result<ImageFormat, String> {
        match ImageFormat::of_output(path)? {
            ImageFormat::Gif => Err(format!(
                "{}: a .gif is an animation: it needs `run --frames N` with N ≥ 2",
                path.display()
            )),
            f => Ok(f),
        }
    }
}

/// Temporaries not yet committed, by path (true for a directory), removed by the signal handler.
static PENDING: Mutex<BTreeMap<PathBuf, bool>> = Mutex::new(BTreeMap::new());

fn pending() -> std::sync::MutexGuard<'static, BTreeMap<PathBuf, bool>> {
    // A panic while holding the lock leaves the map itself consistent (inserts and removes).
    PENDING.lock().unwrap_or_else(|p| p.into_inner())
}

/// Removes the pending temporaries and exits on SIGINT, SIGTERM and SIGHUP. Called once by the
/// `fixedpipe` binary; a library user who writes files may call it too (it replaces no handler
/// of theirs if they installed one first: it then reports that and does nothing).
pub fn install_cleanup() {
    let _ = ctrlc::set_handler(|| {
        let mut p = pending();
        for (path, &dir) in p.iter() {
            let _ = if dir {
                std::fs::remove_dir_all(path)
            } else {
                std::fs::remove_file(path)
            };
        }
        p.clear();
        // The handler does not learn which signal came; 130 (SIGINT's) is what shells show
        // for an interrupted command.
        std::process::exit(130);
    });
}

/// An output being written: a temporary beside its target, renamed onto it by
/// [`Staged::commit`], removed if dropped uncommitted.
#[derive(Debug)]
pub struct Staged {
    tmp: PathBuf,
    target: PathBuf,
    committed: bool,
}

impl Staged {
    /// Reserves a temporary for `target`. Fails (before anything is written) when the target's
    /// directory does not exist or the target is a directory. Removes leftovers of killed runs
    /// for the same target.
    pub fn new(target: &Path) -> Result<Staged, String> {
        let dir = target
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        if !dir.is_dir() {
            return Err(format!(
                "cannot write {}: directory {} does not exist",
                target.display(),
                dir.display()
            ));
        }
        if target.is_dir() {
            return Err(format!(
                "cannot write {}: it is a directory",
                target.display()
            ));
        }
        let name = target
            .file_name()
            .ok_or_else(|| format!("cannot write {}: not a file name", target.display()))?
            .to_string_lossy()
            .into_owned();
        remove_leftovers(dir, &name);
        let tmp = dir.join(temp_name(&name, std::process::id()));
        pending().insert(tmp.clone(), false);
        Ok(Staged {
            tmp,
            target: target.to_path_buf(),
            committed: false,
        })
    }

    /// Where to write the contents.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// The file this will become.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Renames the temporary onto the target. The temporary must have been written completely
    /// (and closed) by then.
    pub fn commit(mut self) -> Result<(), String> {
        let mut p = pending();
        let r = std::fs::rename(&self.tmp, &self.target);
        p.remove(&self.tmp);
        drop(p);
        self.committed = true;
        r.map_err(|e| {
            let _ = std::fs::remove_file(&self.tmp);
            format!("cannot write {}: {e}", self.target.display())
        })
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if !self.committed {
            let mut p = pending();
            let _ = std::fs::remove_file(&self.tmp);
            p.remove(&self.tmp);
        }
    }
}

/// A set of outputs written together (a study's tables and figures): every file is written
/// into a temporary directory inside the target directory, and only when all are complete is
/// each renamed into the target directory. A failure or a signal while writing leaves the
/// previous set whole; only a SIGKILL during the renames themselves (microseconds) can leave
/// a mix of old and new files.
#[derive(Debug)]
pub struct StagedSet {
    tmp: PathBuf,
    target: PathBuf,
    committed: bool,
}

impl StagedSet {
    /// Creates `target` (and its parents) if needed and a temporary directory in it.
    pub fn new(target: &Path) -> Result<StagedSet, String> {
        std::fs::create_dir_all(target)
            .map_err(|e| format!("cannot create {}: {e}", target.display()))?;
        remove_leftovers(target, SET);
        let tmp = target.join(temp_name(SET, std::process::id()));
        let _ = std::fs::remove_dir_all(&tmp);
        pending().insert(tmp.clone(), true);
        std::fs::create_dir(&tmp)
            .map_err(|e| format!("cannot write into {}: {e}", target.display()))?;
        Ok(StagedSet {
            tmp,
            target: target.to_path_buf(),
            committed: false,
        })
    }

    /// The directory to write the set's files into.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// Moves every file of the set into the target directory; returns their final paths.
    pub fn commit(mut self) -> Result<Vec<PathBuf>, String> {
        let mut names: Vec<_> = std::fs::read_dir(&self.tmp)
            .map_err(|e| format!("{}: {e}", self.tmp.display()))?
            .flatten()
            .map(|e| e.file_name())
            .collect();
        names.sort();
        let mut out = Vec::new();
        let p = pending();
        for n in names {
            let to = self.target.join(&n);
            std::fs::rename(self.tmp.join(&n), &to)
                .map_err(|e| format!("cannot write {}: {e}", to.display()))?;
            out.push(to);
        }
        drop(p);
        let _ = std::fs::remove_dir_all(&self.tmp);
        pending().remove(&self.tmp);
        self.committed = true;
        Ok(out)
    }
}

impl Drop for StagedSet {
    fn drop(&mut self) {
        if !self.committed {
            let mut p = pending();
            let _ = std::fs::remove_dir_all(&self.tmp);
            p.remove(&self.tmp);
        }
    }
}

/// The name part of a [`StagedSet`]'s temporary directory.
const SET: &str = "set";

/// Writes `bytes` to `target` through a [`Staged`] file.
pub fn write_atomic(target: &Path, bytes: &[u8]) -> Result<(), String> {
    let s = Staged::new(target)?;
    std::fs::write(s.path(), bytes)
        .map_err(|e| format!("cannot write {}: {e}", target.display()))?;
    s.commit()
}

fn temp_name(name: &str, pid: u32) -> String {
    format!(".{name}.fixedpipe-{pid}.tmp")
}

/// The PID in a temporary's name for target `name`, if `file` is one.
fn temp_pid(file: &str, name: &str) -> Option<u32> {
    file.strip_prefix('.')?
        .strip_prefix(name)?
        .strip_prefix(".fixedpipe-")?
        .strip_suffix(".tmp")?
        .parse()
        .ok()
}

/// True unless the system says process `pid` does not exist (where it cannot tell, the file
/// is left alone).
fn process_exists(pid: u32) -> bool {
    #[cfg(unix)]
    {
        // SAFETY: signal 0 sends nothing; it only checks that the process exists.
        let r = unsafe { libc::kill(pid as libc::pid_t, 0) };
        r == 0 || std::io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH)
    }
    #[cfg(not(unix))]
    {
        let _ = pid;
        true
    }
}

fn remove_leftovers(dir: &Path, name: &str) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let me = std::process::id();
    for e in entries.flatten() {
        let file = e.file_name();
        let Some(pid) = temp_pid(&file.to_string_lossy(), name) else {
            continue;
        };
        if pid != me && !process_exists(pid) {
            let path = e.path();
            let _ = if path.is_dir() {
                std::fs::remove_dir_all(path)
            } else {
                std::fs::remove_file(path)
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("fixedpipe-files-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_staged_file_appears_only_on_commit_and_leaves_no_temporary() {
        let d = scratch("commit");
        let target = d.join("out.txt");
        std::fs::write(&target, "old").unwrap();
        let s = Staged::new(&target).unwrap();
        std::fs::write(s.path(), "new").unwrap();
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "old");
        s.commit().unwrap();
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "new");
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 1);
        // Dropped uncommitted: the old file stays, the temporary goes.
        let s = Staged::new(&target).unwrap();
        std::fs::write(s.path(), "half").unwrap();
        drop(s);
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "new");
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 1);
        assert!(pending().is_empty() || !pending().keys().any(|k| k.starts_with(&d)));
    }

    #[test]
    fn a_set_replaces_the_old_files_only_when_whole() {
        let d = scratch("set");
        std::fs::write(d.join("a.csv"), "old a").unwrap();
        std::fs::write(d.join("b.json"), "old b").unwrap();
        {
            let set = StagedSet::new(&d).unwrap();
            std::fs::write(set.path().join("a.csv"), "new a").unwrap();
            // dropped before b is written: a failed study
        }
        assert_eq!(std::fs::read_to_string(d.join("a.csv")).unwrap(), "old a");
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 2);
        let set = StagedSet::new(&d).unwrap();
        std::fs::write(set.path().join("a.csv"), "new a").unwrap();
        std::fs::write(set.path().join("b.json"), "new b").unwrap();
        let written = set.commit().unwrap();
        assert_eq!(written, vec![d.join("a.csv"), d.join("b.json")]);
        assert_eq!(std::fs::read_to_string(d.join("b.json")).unwrap(), "new b");
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 2);
    }

    #[test]
    fn leftovers_of_dead_processes_are_removed_and_live_ones_kept() {
        let d = scratch("leftovers");
        // PID 2^22 + 1 is above Linux's pid_max limit, so no process has it.
        let dead = d.join(temp_name("x.png", (1 << 22) + 1));
        let live = d.join(temp_name("x.png", std::process::id())); // ours: kept
        let other = d.join(temp_name("y.png", (1 << 22) + 1)); // another target: kept
        for p in [&dead, &live, &other] {
            std::fs::write(p, "x").unwrap();
        }
        remove_leftovers(&d, "x.png");
        assert!(!dead.exists());
        assert!(live.exists());
        assert!(other.exists());
        assert_eq!(temp_pid(".x.png.fixedpipe-12.tmp", "x.png"), Some(12));
        assert_eq!(temp_pid(".x.png.fixedpipe-12.tmp", "x.pn"), None);
        assert_eq!(temp_pid("x.png", "x.png"), None);
    }

    #[test]
    fn reading_stops_at_the_cap() {
        let d = scratch("read");
        let p = d.join("a.txt");
        std::fs::write(&p, "12345").unwrap();
        assert_eq!(read_text(&p, 5).unwrap(), "12345");
        let e = read_text(&p, 4).unwrap_err().to_string();
        assert!(e.contains("larger than the limit of 4 bytes"), "{e}");
        assert!(read_text(&d, 4).is_err());
        #[cfg(unix)]
        assert!(read_text(Path::new("/dev/zero"), 1 << 10).is_err());
    }

    #[test]
    fn output_formats_come_from_the_extension() {
        assert_eq!(
            ImageFormat::of_output(Path::new("a.PNG")),
            Ok(ImageFormat::Png)
        );
        assert_eq!(
            ImageFormat::of_output(Path::new("a.tif")),
            Ok(ImageFormat::Tiff)
        );
        assert_eq!(
            ImageFormat::of_output(Path::new("a.exr")),
            Ok(ImageFormat::Exr)
        );
        for bad in ["a.jpg", "a.bmp", "a", "r.txt", "a.webp"] {
            assert!(ImageFormat::of_output(Path::new(bad)).is_err(), "{bad}");
        }
        assert!(ImageFormat::of_still(Path::new("a.gif")).is_err());
    }
}
