//! Markdown tables of the reports: a header row, its separator, and one row per record.

use std::fmt::Write;

/// Appends a markdown table with the column names `head` and the rows `rows`, each a cell per
/// column, already formatted.
pub fn table(m: &mut String, head: &[String], rows: impl IntoIterator<Item = Vec<String>>) {
    let _ = writeln!(m, "| {} |", head.join(" | "));
    let _ = writeln!(m, "|{}", "---|".repeat(head.len()));
    for row in rows {
        let _ = writeln!(m, "| {} |", row.join(" | "));
    }
}

/// The column names `first`, then `rest`.
pub fn columns(first: &[&str], rest: impl IntoIterator<Item = String>) -> Vec<String> {
    first.iter().map(|s| s.to_string()).chain(rest).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_table_has_a_header_a_separator_and_its_rows() {
        let mut m = String::new();
        let head = columns(&["Method"], ["a".to_string(), "b".to_string()]);
        table(&mut m, &head, [vec!["Ours".into(), "1".into(), "2".into()]]);
        assert_eq!(m, "| Method | a | b |\n|---|---|---|\n| Ours | 1 | 2 |\n");
    }
}
