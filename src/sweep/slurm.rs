//! The Slurm job array of a study: an `sbatch` script whose task `I` of
//! `N` runs `torqueloop sweep run --shard I/N` on the shared study
//! directory (`$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT`). Every
//! path in it is absolute, so it runs from any directory of a node that
//! sees the same file system.

use std::path::Path;

/// What the script needs.
#[derive(Clone, Debug)]
pub struct ArrayJob<'a> {
    pub sweep_name: &'a str,
    /// The torqueloop executable, absolute.
    pub exe: &'a Path,
    /// The sweep file, absolute.
    pub sweep_file: &'a Path,
    /// The study directory, absolute (shared between the nodes).
    pub out: &'a Path,
    /// The directory the tasks run in (the submitter's), absolute.
    pub workdir: &'a Path,
    /// Array tasks (≥ 1).
    pub tasks: usize,
    /// CPUs per task = `--jobs` of each task's `sweep run`.
    pub cpus_per_task: usize,
    /// Extra `#SBATCH` lines (`--partition=…`, `--time=…`), as given.
    pub extra: &'a [String],
}

/// Quotes `s` for a POSIX shell.
pub fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"/._-+=:,@".contains(&b))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// The `sbatch` script.
pub fn script(job: &ArrayJob) -> String {
    let q = |p: &Path| shell_quote(&p.display().to_string());
    let mut s = String::from("#!/bin/sh\n");
    s.push_str(&format!("#SBATCH --job-name=tl-{}\n", job.sweep_name));
    s.push_str(&format!("#SBATCH --array=0-{}\n", job.tasks.max(1) - 1));
    s.push_str(&format!(
        "#SBATCH --cpus-per-task={}\n",
        job.cpus_per_task.max(1)
    ));
    s.push_str("#SBATCH --ntasks=1\n");
    s.push_str(&format!(
        "#SBATCH --output={}\n",
        job.out.join("slurm-%A_%a.out").display()
    ));
    for e in job.extra {
        s.push_str(&format!("#SBATCH {e}\n"));
    }
    s.push_str(
        "# Written by `torqueloop sweep slurm`: array task I of N runs the I-th slice\n\
         # (cases with index ≡ I mod N) of the study into the shared directory.\n\
         set -eu\n",
    );
    s.push_str(&format!("cd {}\n", q(job.workdir)));
    s.push_str(&format!(
        "exec {} sweep run {} --out {} --jobs {} --shard \"$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT\"\n",
        q(job.exe),
        q(job.sweep_file),
        q(job.out),
        job.cpus_per_task.max(1)
    ));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_script_runs_one_shard_per_array_task() {
        let extra = vec!["--partition=debug".to_string()];
        let s = script(&ArrayJob {
            sweep_name: "g",
            exe: Path::new("/opt/tl/torqueloop"),
            sweep_file: Path::new("/w/my sweep.toml"),
            out: Path::new("/shared/runs/g"),
            workdir: Path::new("/w"),
            tasks: 4,
            cpus_per_task: 2,
            extra: &extra,
        });
        assert!(
            s.starts_with("#!/bin/sh\n#SBATCH --job-name=tl-g\n#SBATCH --array=0-3\n"),
            "{s}"
        );
        assert!(s.contains("#SBATCH --cpus-per-task=2\n"));
        assert!(s.contains("#SBATCH --partition=debug\n"));
        assert!(s.contains("#SBATCH --output=/shared/runs/g/slurm-%A_%a.out\n"));
        assert!(s.contains(
            "exec /opt/tl/torqueloop sweep run '/w/my sweep.toml' --out /shared/runs/g --jobs 2 \
             --shard \"$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT\"\n"
        ), "{s}");
        assert_eq!(shell_quote("it's"), "'it'\\''s'");
    }
}
