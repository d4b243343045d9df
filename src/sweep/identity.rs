//! A case's run identity: the experiment name its processes meet under in
//! shared memory (iceoryx2 service names are made from it).
//!
//! Until runs carry their own identity (issue 23), each case gets a unique
//! experiment name: `<sweep>-<case id, 12 hex digits>-<process id, hex>`.
//! The process id of the `sweep run` that starts the case makes two
//! attempts at one case (a killed study's orphan and its resume, two
//! shards on one node given the same slice by mistake) never meet either.
//! This is the one place to switch to issue 23's identity.

/// Hex digits of the case id in the name.
const ID_DIGITS: usize = 12;

/// The experiment name of case `id` of sweep `sweep`, started by process
/// `pid`: at most 32 + 1 + 12 + 1 + 8 = 54 characters, within
/// [`crate::ipc::names::MAX_EXPERIMENT_NAME_LEN`].
pub fn case_experiment_name(sweep: &str, id: &str, pid: u32) -> String {
    let id = &id[..id.len().min(ID_DIGITS)];
    format!("{sweep}-{id}-{pid:x}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::file::MAX_SWEEP_NAME_LEN;

    #[test]
    fn names_are_valid_experiment_names_even_at_the_limits() {
        let sweep = "s".repeat(MAX_SWEEP_NAME_LEN);
        let n = case_experiment_name(&sweep, "0123456789abcdef", u32::MAX);
        assert!(crate::ipc::validate_experiment_name(&n).is_ok(), "{n}");
        assert_eq!(n, format!("{sweep}-0123456789ab-ffffffff"));
        assert_ne!(
            case_experiment_name("a", "0123456789abcdef", 1),
            case_experiment_name("a", "0123456789abcdef", 2)
        );
    }
}
