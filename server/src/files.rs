//! Reading the project's file formats from disk, with errors that name the file.

use anyhow::{Context, Result};
use robot_core::grid::OccupancyGrid;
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
}
