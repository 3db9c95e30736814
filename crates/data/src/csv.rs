//! A minimal CSV line splitter (RFC 4180 quoting within one line), enough for the files we read.

/// Splits one CSV line into fields. Quoted fields may contain commas and doubled quotes (`""`);
/// the quotes are removed. Surrounding whitespace of unquoted fields is trimmed.
pub(crate) fn split_line(line: &str) -> Vec<String> {
    let mut fields = Vec::new();
    let mut current = String::new();
    let mut in_quotes = false;
    let mut was_quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        if in_quotes {
            if c == '"' {
                if chars.peek() == Some(&'"') {
                    current.push('"');
                    chars.next();
                } else {
                    in_quotes = false;
                }
            } else {
                current.push(c);
            }
        } else if c == '"' {
            in_quotes = true;
            was_quoted = true;
        } else if c == ',' {
            fields.push(finish(&mut current, was_quoted));
            was_quoted = false;
        } else {
            current.push(c);
        }
    }
    fields.push(finish(&mut current, was_quoted));
    fields
}

fn finish(current: &mut String, was_quoted: bool) -> String {
    let field = std::mem::take(current);
    if was_quoted {
        field
    } else {
        field.trim().to_string()
    }
}

/// Lines of a text file with their 1-based numbers, without line endings (`\n` or `\r\n`).
pub(crate) fn numbered_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.strip_suffix('\r').unwrap_or(l)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_plain_and_quoted_fields() {
        assert_eq!(split_line("a, b ,c"), vec!["a", "b", "c"]);
        assert_eq!(
            split_line(r#",,"scum:Marker1","x,y","say ""hi""""#),
            vec!["", "", "scum:Marker1", "x,y", r#"say "hi""#]
        );
        assert_eq!(split_line(""), vec![""]);
        assert_eq!(split_line("1,"), vec!["1", ""]);
    }

    #[test]
    fn strips_crlf() {
        let lines: Vec<_> = numbered_lines("a\r\nb\nc").collect();
        assert_eq!(lines, vec![(1, "a"), (2, "b"), (3, "c")]);
    }
}
