//! Reading and writing the project's files, with errors that name the file.

use anyhow::Context;
use robot_core::camera::CameraIntrinsics;
use robot_core::grid::OccupancyGrid;
use robot_core::perception::image_input::MAX_DECODE_BYTES;
use robot_core::sim::WorldFile;
use std::fs::{File, OpenOptions};
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// A file that could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// Reading failed.
    #[error("cannot read {}", .path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: io::Error,
    },
    /// Writing failed: the file is as it was, unless only flushing its directory failed.
    #[error("cannot write {}", .path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        source: io::Error,
    },
}

/// Reads a text file, naming it in the error.
pub fn read_text(path: &Path) -> Result<String, FileError> {
    std::fs::read_to_string(path).map_err(|source| FileError::Read {
        path: path.to_path_buf(),
        source,
    })
}

/// Reads a binary file, naming it in the error.
pub fn read_bytes(path: &Path) -> Result<Vec<u8>, FileError> {
    std::fs::read(path).map_err(|source| FileError::Read {
        path: path.to_path_buf(),
        source,
    })
}

/// Reads an image file's bytes, at most what a decodable frame can take
/// ([`MAX_DECODE_BYTES`]): a huge file is refused, not held in memory. Decode them with
/// [`robot_core::perception::image_input::load_image`].
pub fn read_image_bytes(path: &Path) -> anyhow::Result<Vec<u8>> {
    let mut bytes = Vec::new();
    File::open(path)
        .and_then(|f| f.take(MAX_DECODE_BYTES + 1).read_to_end(&mut bytes))
        .context("cannot read the file")?;
    anyhow::ensure!(
        bytes.len() as u64 <= MAX_DECODE_BYTES,
        "larger than the {MAX_DECODE_BYTES} bytes an image may have"
    );
    Ok(bytes)
}

/// Writes a file whole or not at all, even if the process is killed or the power fails: a
/// temporary of its own beside the file, written and flushed to disk, renamed over the file,
/// then the directory flushed so the rename lasts. A symlink is written through: its target is
/// replaced and the link kept. Concurrent writes all succeed; the last rename wins.
pub fn write_atomically(path: &Path, contents: &[u8]) -> Result<(), FileError> {
    let fail = |source| FileError::Write {
        path: path.to_path_buf(),
        source,
    };
    let target = follow_symlinks(path).map_err(fail)?;
    let (temporary, file) = create_temporary(&target).map_err(fail)?;
    if let Err(source) = fill_and_rename(file, &temporary, &target, contents) {
        let _ = std::fs::remove_file(&temporary);
        return Err(fail(source));
    }
    sync_directory(&target).map_err(fail)
}

/// The temporary gets the contents, on disk, then takes the target's name.
fn fill_and_rename(
    mut file: File,
    temporary: &Path,
    target: &Path,
    contents: &[u8],
) -> io::Result<()> {
    keep_permissions(target, &file)?;
    file.write_all(contents)?;
    file.sync_all()?;
    drop(file);
    std::fs::rename(temporary, target)
}

/// Links followed before giving up, as the kernel does (`ELOOP`).
const MAX_SYMLINKS: usize = 40;

/// The file a path names once its symlinks are followed (the path itself if it does not exist
/// yet), so that a save replaces the target and not the link.
fn follow_symlinks(path: &Path) -> io::Result<PathBuf> {
    let mut path = path.to_path_buf();
    for _ in 0..MAX_SYMLINKS {
        match std::fs::symlink_metadata(&path) {
            Ok(meta) if meta.file_type().is_symlink() => {
                let link = std::fs::read_link(&path)?;
                // A relative link is relative to the link's directory; `join` keeps an
                // absolute one as it is.
                path = match path.parent() {
                    Some(dir) => dir.join(link),
                    None => link,
                };
            }
            Ok(_) => return Ok(path),
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(path),
            Err(e) => return Err(e),
        }
    }
    Err(io::Error::other("too many levels of symbolic links"))
}

/// Tells the temporaries of one process apart.
static TEMPORARIES: AtomicU64 = AtomicU64::new(0);

/// `.NAME.PID.N.tmp` beside `path`, with a number no other write in this process uses.
fn temporary_name(path: &Path) -> io::Result<PathBuf> {
    let name = path
        .file_name()
        .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "the path has no file name"))?;
    let n = TEMPORARIES.fetch_add(1, Ordering::Relaxed);
    Ok(path.with_file_name(format!(
        ".{}.{}.{n}.tmp",
        name.to_string_lossy(),
        std::process::id()
    )))
}

/// A new temporary beside `path`, created exclusively: a name left over by a crashed process
/// with a reused id is skipped, never shared.
fn create_temporary(path: &Path) -> io::Result<(PathBuf, File)> {
    loop {
        let temporary = temporary_name(path)?;
        match OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&temporary)
        {
            Ok(file) => return Ok((temporary, file)),
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
}

/// Gives the new file the permissions of the one it replaces (a private file stays private).
fn keep_permissions(path: &Path, file: &File) -> io::Result<()> {
    match std::fs::metadata(path) {
        Ok(meta) => file.set_permissions(meta.permissions()),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e),
    }
}

/// Flushes the directory holding `path`, so that a rename into it survives a power failure.
#[cfg(unix)]
fn sync_directory(path: &Path) -> io::Result<()> {
    let dir = match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir,
        _ => Path::new("."),
    };
    File::open(dir)?.sync_all()
}

/// Directories cannot be opened to be flushed here; the rename is as durable as the system
/// makes it.
#[cfg(not(unix))]
fn sync_directory(_path: &Path) -> io::Result<()> {
    Ok(())
}

/// Reads a course `.map` file; errors name the file and the line.
pub fn read_map(path: &Path) -> anyhow::Result<OccupancyGrid> {
    let text = read_text(path)?;
    OccupancyGrid::from_map_str(&text).with_context(|| format!("{}: invalid .map", path.display()))
}

/// The built-in worlds, by name.
const BUILT_IN_WORLDS: [(&str, &str); 3] = [
    ("maze", include_str!("../../static/worlds/maze.world")),
    ("convex", include_str!("../../static/worlds/convex.world")),
    (
        "warehouse",
        include_str!("../../static/worlds/warehouse.world"),
    ),
];

/// A simulator world: a built-in name (`maze`, `convex`, `warehouse`) or a `.world` file.
pub fn read_world(spec: &str) -> anyhow::Result<WorldFile> {
    if let Some((_, text)) = BUILT_IN_WORLDS.iter().find(|(name, _)| *name == spec) {
        return WorldFile::parse(text).with_context(|| format!("built-in world {spec}"));
    }
    let path = Path::new(spec);
    if path.extension().is_none_or(|e| e != "world") {
        anyhow::bail!("{spec}: not a built-in world (maze, convex, warehouse) nor a .world file");
    }
    WorldFile::parse(&read_text(path)?)
        .with_context(|| format!("{}: invalid world", path.display()))
}

/// A camera file: TOML with `width`, `height`, `fx`, `fy`, `cx`, `cy` (px) and optionally
/// `distortion = [k1, k2, p1, p2, k3]`; every value within its range.
pub fn read_camera(path: &Path) -> anyhow::Result<CameraIntrinsics> {
    parse_camera(&read_text(path)?)
        .with_context(|| format!("{}: invalid camera file", path.display()))
}

/// A camera file's text (public for the fuzz targets).
pub fn parse_camera(text: &str) -> anyhow::Result<CameraIntrinsics> {
    let camera: CameraIntrinsics = toml::from_str(text)?;
    camera.validate()?;
    Ok(camera)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_file(name: &str, contents: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("botlab-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join(name);
        std::fs::write(&path, contents).expect("write temp file");
        path
    }

    /// A directory of the test's own, emptied first.
    fn temp_dir(test: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("botlab-files-{}-{test}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        dir
    }

    fn names(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .expect("list the dir")
            .map(|e| {
                e.expect("an entry")
                    .file_name()
                    .to_string_lossy()
                    .into_owned()
            })
            .collect();
        names.sort();
        names
    }

    #[test]
    fn atomic_write_replaces_whole_and_leaves_no_temporary() {
        let dir = temp_dir("replace");
        let path = dir.join("out.txt");
        std::fs::write(&path, "old").expect("write");
        write_atomically(&path, b"new").expect("writable");
        assert_eq!(std::fs::read_to_string(&path).expect("readable"), "new");
        assert_eq!(names(&dir), ["out.txt"]);
        assert!(write_atomically(&dir.join("missing-dir/x"), b"x").is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn concurrent_writes_to_one_file_all_succeed_and_leave_one_whole_version() {
        let dir = temp_dir("concurrent");
        let path = dir.join("robot.toml");
        let versions: Vec<String> = (0..8).map(|i| format!("{i}\n").repeat(10_000)).collect();
        std::thread::scope(|s| {
            for version in &versions {
                let path = &path;
                s.spawn(move || {
                    for _ in 0..20 {
                        write_atomically(path, version.as_bytes()).expect("each write succeeds");
                    }
                });
            }
        });
        let text = std::fs::read_to_string(&path).expect("readable");
        assert!(versions.contains(&text), "one version, whole");
        assert_eq!(names(&dir), ["robot.toml"], "no temporary left behind");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn temporaries_have_names_of_their_own_beside_the_file() {
        let path = Path::new("/some/dir/robot.toml");
        let (a, b) = (
            temporary_name(path).expect("a name"),
            temporary_name(path).expect("a name"),
        );
        assert_ne!(a, b);
        assert_eq!(a.parent(), path.parent());
        let name = a
            .file_name()
            .expect("a name")
            .to_string_lossy()
            .into_owned();
        assert!(
            name.starts_with(".robot.toml.") && name.ends_with(".tmp"),
            "{name}"
        );
    }

    #[test]
    fn a_failed_write_leaves_no_temporary() {
        let dir = temp_dir("failed");
        std::fs::create_dir(dir.join("taken")).expect("a directory in the way");
        let err =
            write_atomically(&dir.join("taken"), b"x").expect_err("a directory is in the way");
        assert!(format!("{err:#}").contains("taken"), "{err:#}");
        assert_eq!(names(&dir), ["taken"]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[cfg(unix)]
    #[test]
    fn writing_through_a_symlink_replaces_the_target_and_keeps_the_link() {
        let dir = temp_dir("symlink");
        std::fs::create_dir(dir.join("real")).expect("a subdirectory");
        std::fs::write(dir.join("real/robot.toml"), "old").expect("write");
        std::os::unix::fs::symlink("real/robot.toml", dir.join("link.toml")).expect("symlink");
        std::os::unix::fs::symlink("link.toml", dir.join("chain.toml")).expect("symlink");
        write_atomically(&dir.join("chain.toml"), b"new").expect("writable");
        let link = std::fs::symlink_metadata(dir.join("chain.toml")).expect("the link");
        assert!(link.file_type().is_symlink(), "the link is kept");
        assert_eq!(
            std::fs::read_to_string(dir.join("real/robot.toml")).expect("readable"),
            "new"
        );
        assert_eq!(
            names(&dir.join("real")),
            ["robot.toml"],
            "the temporary was beside the target"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[cfg(unix)]
    #[test]
    fn a_write_keeps_the_files_permissions() {
        use std::os::unix::fs::PermissionsExt;
        let dir = temp_dir("permissions");
        let path = dir.join("robot.toml");
        std::fs::write(&path, "old").expect("write");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).expect("chmod");
        write_atomically(&path, b"new").expect("writable");
        let mode = std::fs::metadata(&path)
            .expect("metadata")
            .permissions()
            .mode();
        assert_eq!(mode & 0o777, 0o600);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn missing_map_names_the_file() {
        let e = read_map(Path::new("/nonexistent/botlab/x.map")).expect_err("missing");
        assert!(
            format!("{e:#}").contains("/nonexistent/botlab/x.map"),
            "{e:#}"
        );
    }

    #[test]
    fn malformed_map_names_the_file_and_the_line() {
        let path = temp_file("short-row.map", "0 0 2 2 0.05\n1 2 \n3 \n");
        let e = format!("{:#}", read_map(&path).expect_err("malformed"));
        assert!(e.contains("short-row.map") && e.contains("line 3"), "{e}");
    }

    #[test]
    fn worlds_are_built_in_names_or_world_files() {
        assert!(read_world("maze").is_ok() && read_world("convex").is_ok());
        let err = format!("{:#}", read_world("moon").expect_err("unknown"));
        assert!(err.contains("not a built-in world"), "{err}");
        let err = format!(
            "{:#}",
            read_world("/nonexistent/x.world").expect_err("missing")
        );
        assert!(err.contains("cannot read"), "{err}");
    }
}
