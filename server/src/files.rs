//! Reading the project's file formats from disk, with errors that name the file.

use anyhow::{Context, Result};
use robot_core::grid::OccupancyGrid;
use robot_core::sim::WorldFile;
use std::path::Path;

/// Reads a text file, naming it in the error.
pub fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))
}

/// Reads a binary file, naming it in the error.
pub fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))
}

/// Writes a file whole or not at all: into a temporary beside it, then renamed over it.
pub fn write_atomically(path: &Path, contents: &[u8]) -> Result<()> {
    let name = path
        .file_name()
        .with_context(|| format!("{} is not a file name", path.display()))?;
    let temporary = path.with_file_name(format!(".{}.partial", name.to_string_lossy()));
    std::fs::write(&temporary, contents)
        .and_then(|()| std::fs::rename(&temporary, path))
        .inspect_err(|_| {
            let _ = std::fs::remove_file(&temporary);
        })
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Reads a course `.map` file; errors name the file and the line.
pub fn read_map(path: &Path) -> Result<OccupancyGrid> {
    let text = read_text(path)?;
    OccupancyGrid::from_map_str(&text).with_context(|| format!("{}: invalid .map", path.display()))
}

/// The built-in worlds, by name.
const BUILT_IN_WORLDS: [(&str, &str); 2] = [
    ("maze", include_str!("../../static/worlds/maze.world")),
    ("convex", include_str!("../../static/worlds/convex.world")),
];

/// A simulator world: a built-in name (`maze`, `convex`) or a `.world` file.
pub fn read_world(spec: &str) -> Result<WorldFile> {
    if let Some((_, text)) = BUILT_IN_WORLDS.iter().find(|(name, _)| *name == spec) {
        return WorldFile::parse(text).with_context(|| format!("built-in world {spec}"));
    }
    let path = Path::new(spec);
    if path.extension().is_none_or(|e| e != "world") {
        anyhow::bail!("{spec}: not a built-in world (maze, convex) nor a .world file");
    }
    WorldFile::parse(&read_text(path)?)
        .with_context(|| format!("{}: invalid world", path.display()))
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

    #[test]
    fn atomic_write_replaces_whole_and_leaves_no_temporary() {
        let path = temp_file("out.txt", "old");
        write_atomically(&path, b"new").expect("writable");
        assert_eq!(std::fs::read_to_string(&path).expect("readable"), "new");
        let dir = path.parent().expect("dir");
        assert!(!dir.join(".out.txt.partial").exists());
        assert!(write_atomically(&dir.join("missing-dir/x"), b"x").is_err());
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
