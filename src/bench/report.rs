//! `--report FILE` of the bench commands: each bench writes its own section of one Markdown file
//! (docs/benchmarks.md), replacing the section it wrote before and keeping the others. The file's
//! head lists every section with the command, the softbed build and the machine it ran on.

use crate::error::{Error, Result};
use std::path::Path;

/// Where a section starts: `<!-- bench KEY | command | softbed | machine | date -->`.
const BEGIN: &str = "<!-- bench ";
/// Where it ends: `<!-- end bench KEY -->`.
const END: &str = "<!-- end bench ";

/// One section of the report, as a bench writes it.
pub struct Section<'a> {
    /// What names the section in the file (e.g. `stokes`, `accuracy hex-array`).
    pub key: &'a str,
    pub title: &'a str,
    /// The command that wrote it, as typed.
    pub command: &'a str,
    /// softbed's version and commit.
    pub softbed: &'a str,
    pub machine: &'a str,
    pub date: &'a str,
    /// The tables and notes (Markdown; its headings are put under the section's).
    pub body: &'a str,
}

/// A section read back from the file: its provenance and its text (title and body).
#[derive(Debug)]
struct Stored {
    key: String,
    command: String,
    softbed: String,
    machine: String,
    date: String,
    text: String,
}

/// The bench command as it was typed, with the program named `softbed`.
pub fn command_line() -> String {
    let mut args = std::env::args();
    let _program = args.next();
    std::iter::once("softbed".to_string())
        .chain(args.map(|a| {
            if a.contains(' ') {
                format!("\"{a}\"")
            } else {
                a
            }
        }))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Today's date (UTC), from the system clock.
pub fn today() -> String {
    let days = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() / 86400) as i64;
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days + 719468;
    let era = z.div_euclid(146097);
    let doe = z - era * 146097;
    let yoe = (doe - doe / 1460 + doe / 36524 - doe / 146096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}

/// Writes `section` into the report at `path` (atomically), in place of the section of the same
/// key if there is one, else after the others; the head is written anew from every section.
pub fn update(path: &Path, section: &Section) -> Result<()> {
    let old = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(Error::io(path, e)),
    };
    let mut sections = parse(&old).map_err(|e| Error::Usage(format!("{}: {e}", path.display())))?;
    let new = Stored {
        key: section.key.into(),
        command: section.command.into(),
        softbed: section.softbed.into(),
        machine: section.machine.into(),
        date: section.date.into(),
        text: format!(
            "## {}\n\n{}\n",
            section.title,
            demoted(section.body.trim_end())
        ),
    };
    match sections.iter_mut().find(|s| s.key == new.key) {
        Some(s) => *s = new,
        None => sections.push(new),
    }
    crate::io::write_atomic(path, render(&sections).as_bytes())
}

/// The sections of a report this module wrote (none in an empty file).
fn parse(text: &str) -> std::result::Result<Vec<Stored>, String> {
    let mut sections = Vec::new();
    let mut rest = text;
    while let Some(at) = rest.find(BEGIN) {
        let after = &rest[at + BEGIN.len()..];
        let close = after
            .find("-->")
            .ok_or("a section's opening comment is not closed")?;
        let fields: Vec<&str> = after[..close].split(" | ").map(str::trim).collect();
        let [key, command, softbed, machine, date] = fields[..] else {
            return Err(format!(
                "a section's opening comment has {} fields, not 5",
                fields.len()
            ));
        };
        let body = &after[close + 3..];
        let end = format!("{END}{key} -->");
        let stop = body
            .find(&end)
            .ok_or_else(|| format!("section `{key}` has no `{end}`"))?;
        sections.push(Stored {
            key: key.into(),
            command: command.into(),
            softbed: softbed.into(),
            machine: machine.into(),
            date: date.into(),
            text: body[..stop].trim().to_string() + "\n",
        });
        rest = &body[stop + end.len()..];
    }
    Ok(sections)
}

fn render(sections: &[Stored]) -> String {
    let mut out = String::from(
        "# Benchmarks\n\n\
         Every section of this file is written by the bench command it names, run with\n\
         `--report docs/benchmarks.md` on a release build; each holds its reference runs (PETSc's own\n\
         examples, a rigid solve of the same scene) from the same run, and the ratios to them.\n\n\
         | section | command | softbed | machine | date |\n|---|---|---|---|---|\n",
    );
    for s in sections {
        out += &format!(
            "| {} | `{}` | {} | {} | {} |\n",
            s.key, s.command, s.softbed, s.machine, s.date
        );
    }
    for s in sections {
        out += &format!(
            "\n{BEGIN}{} | {} | {} | {} | {} -->\n{}{END}{} -->\n",
            s.key, s.command, s.softbed, s.machine, s.date, s.text, s.key
        );
    }
    out
}

/// Markdown with each heading one level down (under a section's `##`).
fn demoted(body: &str) -> String {
    body.lines()
        .map(|l| {
            if l.starts_with('#') {
                format!("#{l}")
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn section<'a>(key: &'a str, softbed: &'a str, body: &'a str) -> Section<'a> {
        Section {
            key,
            title: "A bench",
            command: "softbed bench x",
            softbed,
            machine: "2 cores",
            date: "2026-12-24",
            body,
        }
    }

    #[test]
    fn a_section_replaces_its_own_and_keeps_the_others() {
        let path = std::env::temp_dir().join(format!("softbed-{}-report.md", std::process::id()));
        let _ = std::fs::remove_file(&path);
        update(&path, &section("stokes", "0.1.0 (aaa)", "| a |\n## Fit")).unwrap();
        update(&path, &section("soft", "0.1.0 (bbb)", "soft table")).unwrap();
        update(&path, &section("stokes", "0.1.0 (ccc)", "new table")).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        assert!(text.starts_with("# Benchmarks\n"), "{text}");
        // The head names each section's build; the replaced section's old text is gone.
        assert!(
            text.contains("| stokes | `softbed bench x` | 0.1.0 (ccc) |"),
            "{text}"
        );
        assert!(
            text.contains("| soft | `softbed bench x` | 0.1.0 (bbb) |"),
            "{text}"
        );
        assert!(!text.contains("aaa") && !text.contains("| a |"), "{text}");
        assert!(
            text.contains("new table") && text.contains("soft table"),
            "{text}"
        );
        assert!(
            text.find("new table") < text.find("soft table"),
            "order kept"
        );
        assert_eq!(parse(&text).unwrap().len(), 2);
    }

    #[test]
    fn headings_go_under_the_section_and_a_broken_file_is_refused() {
        assert_eq!(demoted("## Fit\ntext"), "### Fit\ntext");
        let e = parse("<!-- bench stokes | a | b | c | d -->\ntext").unwrap_err();
        assert!(e.contains("no `<!-- end bench stokes -->`"), "{e}");
        assert!(parse("<!-- bench stokes | a -->").is_err());
        assert_eq!(today().len(), 10);
    }
}
