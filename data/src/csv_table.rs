//! CSV text of a table (`table.csv`, `refine.csv`, BOP results, ...): a header and rows of
//! already-formatted fields, written by the `csv` crate, so a field holding a comma, a quote or
//! a line break (a class name taken from a models folder) is quoted as RFC 4180 says instead of
//! shifting the columns.

/// The CSV text of `header` and `rows`, one line each, `\n`-terminated.
pub fn csv_text<R, F>(header: &[&str], rows: impl IntoIterator<Item = R>) -> String
where
    R: IntoIterator<Item = F>,
    F: AsRef<[u8]>,
{
    let mut w = csv::WriterBuilder::new()
        .flexible(false)
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    // Writing to memory fails only on rows of different lengths, a bug of the caller's table.
    w.write_record(header)
        .expect("CSV header written to memory");
    for row in rows {
        w.write_record(row)
            .expect("CSV rows have the header's number of fields");
    }
    let bytes = w.into_inner().expect("CSV written to memory");
    String::from_utf8(bytes).expect("CSV of UTF-8 fields is UTF-8")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_fields_are_unquoted_and_separators_in_a_field_are_quoted() {
        let text = csv_text(
            &["id", "name", "auc"],
            [
                vec![
                    "1".to_string(),
                    "002_master_chef_can".into(),
                    "56.9000".into(),
                ],
                vec!["2".to_string(), "box, \"red\"".into(), "1.0".into()],
            ],
        );
        assert_eq!(
            text,
            "id,name,auc\n1,002_master_chef_can,56.9000\n2,\"box, \"\"red\"\"\",1.0\n"
        );
        // And it reads back as three fields.
        let mut r = csv::Reader::from_reader(text.as_bytes());
        let rows: Vec<csv::StringRecord> = r.records().map(|r| r.unwrap()).collect();
        assert_eq!(&rows[1][1], "box, \"red\"");
        assert_eq!(rows[1].len(), 3);
    }
}
