//! Names from an environment file that become parts of output file names
//! (`trajectory_sweep_<action>…csv`, `<metric>_by_<action>.svg`). A label
//! the user chose (an action's `name`, `metric_name`) must already be a
//! harmless file-name part, or the file is refused; a model's variable
//! name used as a label is encoded instead, because FMI allows any string
//! there and `tcl[1].theta` must keep the file names it has always had.

use std::borrow::Cow;

/// Longest label allowed in file names (file names are limited to 255
/// bytes, and a label is combined with a prefix and action values).
pub const MAX_LABEL_LEN: usize = 64;

/// Why `label` cannot be part of a file name, or `None` when it can: one
/// path component of letters, digits, `_`, `-` and `.`, not starting with
/// `.` (no `..`, no hidden files), not empty, at most [`MAX_LABEL_LEN`]
/// characters.
pub fn label_problem(label: &str) -> Option<String> {
    let ok_char = |c: char| c.is_alphanumeric() || matches!(c, '_' | '-' | '.');
    let ok = !label.is_empty()
        && label.chars().count() <= MAX_LABEL_LEN
        && !label.starts_with('.')
        && label.chars().all(ok_char);
    (!ok).then(|| {
        format!(
            "a name used in file names must be one path component of letters, digits, '_', '-' \
             and '.', not starting with '.', of 1 to {MAX_LABEL_LEN} characters"
        )
    })
}

/// `name` as a part of a file name: unchanged when it holds no path
/// separator, `%` or control character and is not `.` or `..`; otherwise
/// those characters (every `.` of `.`/`..`) are written as `%XX`.
pub fn encode(name: &str) -> Cow<'_, str> {
    let dots = name == "." || name == "..";
    let special = |c: char| c == '/' || c == '\\' || c == '%' || c.is_control();
    if !dots && !name.chars().any(special) {
        return Cow::Borrowed(name);
    }
    let mut out = String::with_capacity(name.len() + 8);
    for c in name.chars() {
        if special(c) || (dots && c == '.') {
            let mut buf = [0u8; 4];
            for b in c.encode_utf8(&mut buf).bytes() {
                out.push_str(&format!("%{b:02X}"));
            }
        } else {
            out.push(c);
        }
    }
    Cow::Owned(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_that_are_not_one_plain_component_are_refused() {
        for bad in [
            "../../ESCAPED",
            "../../../X",
            "a/b",
            "..",
            ".",
            ".hidden",
            "",
            "a\\b",
            "a\nb",
            "a b",
            "tab\t",
            &"x".repeat(MAX_LABEL_LEN + 1),
        ] {
            assert!(label_problem(bad).is_some(), "{bad:?} accepted");
        }
        for good in ["k", "mse", "mean_abs_angle", "f-1.5", "größe", "a..b"] {
            assert_eq!(label_problem(good), None, "{good:?} refused");
        }
    }

    #[test]
    fn variable_names_keep_their_file_names_and_separators_are_encoded() {
        for same in ["tcl[1].theta", "der(x)", "controller_New.u2", "k_in"] {
            assert!(matches!(encode(same), Cow::Borrowed(s) if s == same));
        }
        assert_eq!(encode("../../x"), "..%2F..%2Fx");
        assert_eq!(encode(".."), "%2E%2E");
        assert_eq!(encode("a%b\n"), "a%25b%0A");
        assert!(!encode("a/b").contains('/'));
    }
}
