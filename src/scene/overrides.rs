//! `--set KEY=VALUE`: a dotted path into the scene table (numbers index arrays of tables), and a
//! value in TOML syntax (a bare word is taken as a string).

/// Applies one override to a parsed scene; the error says what is wrong with it.
pub fn apply_override(table: &mut toml::Table, assignment: &str) -> Result<(), String> {
    let (key, raw) = assignment.split_once('=').ok_or("expected KEY=VALUE")?;
    let (key, raw) = (key.trim(), raw.trim());
    let value = parse_value(raw);
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(format!("`{key}` is not a dotted key"));
    }
    let mut node = table;
    for (n, part) in parts.iter().enumerate() {
        let last = n + 1 == parts.len();
        if last {
            node.insert(part.to_string(), value);
            return Ok(());
        }
        let next_is_index = parts[n + 1].parse::<usize>().is_ok();
        if next_is_index {
            let k: usize = parts[n + 1].parse().unwrap();
            let generated = node.contains_key("lattice");
            let arr = node
                .get_mut(*part)
                .and_then(|v| v.as_array_mut())
                .ok_or_else(|| match (*part, generated) {
                    ("cylinders", true) => "this scene's cylinders are generated from its \
                                            [lattice]: set lattice keys instead"
                        .to_string(),
                    _ => format!("`{part}` is not an array in this scene"),
                })?;
            let len = arr.len();
            let elem = arr
                .get_mut(k)
                .ok_or(format!("`{part}` has {len} entries, no entry {k}"))?;
            let inner = elem
                .as_table_mut()
                .ok_or(format!("`{part}.{k}` is not a table"))?;
            if n + 2 == parts.len() {
                return Err(format!("`{key}` names a whole entry; set one of its keys"));
            }
            return apply_override(inner, &format!("{}={raw}", parts[n + 2..].join(".")));
        }
        node = node
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or(format!("`{part}` is a value, not a table"))?;
    }
    unreachable!("the loop returns at the last part")
}

fn parse_value(raw: &str) -> toml::Value {
    let doc = format!("v = {raw}");
    match doc.parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").unwrap_or(toml::Value::String(raw.into())),
        Err(_) => toml::Value::String(raw.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn typed_values_and_bare_strings() {
        let mut t = toml::Table::new();
        apply_override(&mut t, "drive.pressure_drop=5").unwrap();
        apply_override(&mut t, "domain.y_boundary=periodic").unwrap();
        apply_override(&mut t, "output.vtk=false").unwrap();
        assert_eq!(t["drive"]["pressure_drop"].as_integer(), Some(5));
        assert_eq!(t["domain"]["y_boundary"].as_str(), Some("periodic"));
        assert_eq!(t["output"]["vtk"].as_bool(), Some(false));
        assert!(apply_override(&mut t, "noequals").is_err());
        assert!(apply_override(&mut t, "drive.pressure_drop.x=1").is_err());
    }

    #[test]
    fn a_beds_cylinders_are_set_through_its_lattice() {
        let mut t: toml::Table = "[lattice]\ncolumns = 4\n".parse().unwrap();
        let e = apply_override(&mut t, "cylinders.0.radius=0.2").unwrap_err();
        assert!(e.contains("generated from its [lattice]"), "{e}");
        let mut t: toml::Table = "[domain]\ncells_x = 4\n".parse().unwrap();
        let e = apply_override(&mut t, "cylinders.0.radius=0.2").unwrap_err();
        assert_eq!(e, "`cylinders` is not an array in this scene");
    }
}
