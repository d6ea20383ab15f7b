//! Crash-safe files: every file is written to a temporary name beside its destination and
//! renamed over it, so an interrupted run never leaves a torn file; a checkpoint is a
//! directory filled under a temporary name and renamed whole, and `latest` names the newest.

use anyhow::{Context, Result};
use std::fs;
use std::path::{Path, PathBuf};

/// `.<tag>-<pid>-<name>` beside `path`: a temporary name in the same directory (so a rename
/// onto `path` is atomic) whose extension stays last (VarStore::save picks its format by it).
fn beside(path: &Path, tag: &str) -> Result<PathBuf> {
    let name = path
        .file_name()
        .with_context(|| format!("{} has no file name", path.display()))?
        .to_string_lossy()
        .into_owned();
    Ok(path.with_file_name(format!(".{tag}-{}-{name}", std::process::id())))
}

/// Writes `path` through `write(temp)` and an atomic rename.
pub fn write_atomic(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let tmp = beside(path, "tmp")?;
    write(&tmp).with_context(|| format!("write {}", tmp.display()))?;
    fs::rename(&tmp, path)
        .with_context(|| format!("rename {} to {}", tmp.display(), path.display()))?;
    Ok(())
}

/// Writes a text file atomically.
pub fn write_text_atomic(path: &Path, text: &str) -> Result<()> {
    write_atomic(path, |p| Ok(fs::write(p, text)?))
}

/// The pointer file of a run directory that names its newest checkpoint.
const LATEST: &str = "latest";
/// Checkpoints of a run kept on disk (the newest ones).
const KEEP: usize = 2;

/// The directory name of the agent taken after `env_steps` transitions: `ckpt-<env steps>`,
/// zero-padded so that names sort by steps (checkpoints and selection's finalists).
pub fn checkpoint_name(env_steps: u64) -> String {
    format!("ckpt-{env_steps:012}")
}

/// Creates checkpoint `name` under `run_dir/checkpoints/` by filling a temporary directory
/// with `fill` and renaming it, then points `latest` at it and prunes older checkpoints.
pub fn commit_checkpoint(
    run_dir: &Path,
    name: &str,
    fill: impl FnOnce(&Path) -> Result<()>,
) -> Result<PathBuf> {
    let root = run_dir.join("checkpoints");
    fs::create_dir_all(&root).with_context(|| format!("create {}", root.display()))?;
    let dst = root.join(name);
    replace_dir(&dst, fill)?;
    write_text_atomic(&run_dir.join(LATEST), &format!("checkpoints/{name}\n"))?;
    let mut all: Vec<PathBuf> = fs::read_dir(&root)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_dir()
                && p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("ckpt-"))
        })
        .collect();
    all.sort();
    if all.len() > KEEP {
        for old in &all[..all.len() - KEEP] {
            if old != &dst {
                let _ = fs::remove_dir_all(old);
            }
        }
    }
    Ok(dst)
}

/// Replaces the directory `dst` with one filled by `fill` under a temporary name: a reader
/// sees the old directory or the new one whole, never a half-written one (between the two
/// renames, briefly, neither).
pub fn replace_dir(dst: &Path, fill: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let tmp = beside(dst, "tmp")?;
    let old = beside(dst, "old")?;
    for d in [&tmp, &old] {
        if d.exists() {
            fs::remove_dir_all(d)?;
        }
    }
    fs::create_dir_all(&tmp).with_context(|| format!("create {}", tmp.display()))?;
    fill(&tmp)?;
    if dst.exists() {
        fs::rename(dst, &old)?;
    }
    fs::rename(&tmp, dst)
        .with_context(|| format!("rename {} to {}", tmp.display(), dst.display()))?;
    if old.exists() {
        fs::remove_dir_all(&old)?;
    }
    Ok(())
}

/// A checkpoint directory from a path that is either one or a run directory with `latest`.
pub fn resolve_checkpoint(path: &Path) -> Result<PathBuf> {
    let pointer = path.join(LATEST);
    if pointer.is_file() {
        let rel = fs::read_to_string(&pointer)?;
        return Ok(path.join(rel.trim()));
    }
    if path.join("config.json").is_file() {
        return Ok(path.to_path_buf());
    }
    anyhow::bail!(
        "{} is neither a checkpoint (no config.json) nor a run directory (no `latest`)",
        path.display()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commits_rename_whole_directories_and_keep_the_newest() {
        let dir = std::env::temp_dir().join(format!("explorer-agent-ckpt-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        for i in 0..4 {
            commit_checkpoint(&dir, &format!("ckpt-{i:08}"), |d| {
                write_text_atomic(&d.join("config.json"), &i.to_string())
            })
            .unwrap();
        }
        let latest = resolve_checkpoint(&dir).unwrap();
        assert!(latest.ends_with("checkpoints/ckpt-00000003"));
        assert_eq!(fs::read_to_string(latest.join("config.json")).unwrap(), "3");
        let left: Vec<_> = fs::read_dir(dir.join("checkpoints")).unwrap().collect();
        assert_eq!(left.len(), 2, "only the two newest remain, no temporaries");
        assert!(resolve_checkpoint(&dir.join("checkpoints/ckpt-00000002")).is_ok());
        fs::remove_dir_all(&dir).unwrap();
    }
}
