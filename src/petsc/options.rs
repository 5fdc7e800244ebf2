use super::{call, comm_world, cstring, owned_str, Result, Session};
use petsc_sys as sys;
use std::ffi::c_char;
use std::path::Path;

/// The process's PETSc options database.
pub struct Options<'s> {
    _session: &'s Session,
}

impl<'s> Options<'s> {
    pub(super) fn new(session: &'s Session) -> Self {
        Options { _session: session }
    }

    /// Reads a PETSc options file; with `prefix`, every option in it gets that prefix
    /// (`-prefix_push p -options_file F -prefix_pop`).
    pub fn insert_file(&self, path: &Path, prefix: Option<&str>) -> Result<()> {
        let file = cstring(&path.to_string_lossy())?;
        if let Some(p) = prefix {
            let p = cstring(p)?;
            call!(PetscOptionsPrefixPush(std::ptr::null_mut(), p.as_ptr()))?;
        }
        let inserted = call!(PetscOptionsInsertFile(
            comm_world(),
            std::ptr::null_mut(),
            file.as_ptr(),
            sys::PETSC_TRUE
        ));
        if prefix.is_some() {
            call!(PetscOptionsPrefixPop(std::ptr::null_mut()))?;
        }
        inserted
    }

    /// Inserts options written as on a command line, e.g. `"-ksp_rtol 1e-10 -ksp_monitor"`.
    pub fn insert_string(&self, options: &str) -> Result<()> {
        let s = cstring(options)?;
        call!(PetscOptionsInsertString(std::ptr::null_mut(), s.as_ptr()))
    }

    /// Whether an option is set (name with its leading dash, e.g. `-ksp_monitor`).
    pub fn has(&self, name: &str) -> Result<bool> {
        let n = cstring(name)?;
        let mut set = sys::PETSC_FALSE;
        call!(PetscOptionsHasName(
            std::ptr::null_mut(),
            std::ptr::null(),
            n.as_ptr(),
            &mut set
        ))?;
        Ok(set == sys::PETSC_TRUE)
    }

    /// A boolean option: false when absent, true when given alone or as 1/true/yes/on.
    pub fn flag(&self, name: &str) -> Result<bool> {
        let n = cstring(name)?;
        let (mut value, mut set) = (sys::PETSC_FALSE, sys::PETSC_FALSE);
        call!(PetscOptionsGetBool(
            std::ptr::null_mut(),
            std::ptr::null(),
            n.as_ptr(),
            &mut value,
            &mut set
        ))?;
        Ok(set == sys::PETSC_TRUE && value == sys::PETSC_TRUE)
    }

    /// The value of an integer option, if set (a value that is not an integer is PETSc's error).
    pub fn int(&self, name: &str) -> Result<Option<i64>> {
        let n = cstring(name)?;
        let (mut value, mut set): (sys::PetscInt, _) = (0, sys::PETSC_FALSE);
        call!(PetscOptionsGetInt(
            std::ptr::null_mut(),
            std::ptr::null(),
            n.as_ptr(),
            &mut value,
            &mut set
        ))?;
        Ok((set == sys::PETSC_TRUE).then_some(value as i64))
    }

    /// The value of an option as a string, if set.
    pub fn get(&self, name: &str) -> Result<Option<String>> {
        let n = cstring(name)?;
        let mut buf = vec![0 as c_char; 1024];
        let mut set = sys::PETSC_FALSE;
        call!(PetscOptionsGetString(
            std::ptr::null_mut(),
            std::ptr::null(),
            n.as_ptr(),
            buf.as_mut_ptr(),
            buf.len(),
            &mut set
        ))?;
        Ok((set == sys::PETSC_TRUE).then(|| owned_str(buf.as_ptr())))
    }

    /// Every option in force, one `-name value` per line (the format of an options file).
    pub fn effective(&self) -> Result<String> {
        let mut all: *mut c_char = std::ptr::null_mut();
        call!(PetscOptionsGetAll(std::ptr::null_mut(), &mut all))?;
        let text = owned_str(all);
        call!(softbed_free(all as *mut _))?;
        Ok(split_options(&text).join("\n") + "\n")
    }

    /// Options that were set but never read by any PETSc object (what `-options_left` reports).
    pub fn unused(&self) -> Result<Vec<String>> {
        let mut n: sys::PetscInt = 0;
        let mut names: *mut *mut c_char = std::ptr::null_mut();
        let mut values: *mut *mut c_char = std::ptr::null_mut();
        call!(PetscOptionsLeftGet(
            std::ptr::null_mut(),
            &mut n,
            &mut names,
            &mut values
        ))?;
        let mut out = Vec::with_capacity(n as usize);
        for k in 0..n as usize {
            let name = owned_str(unsafe { *names.add(k) });
            let value = owned_str(unsafe { *values.add(k) });
            out.push(if value.is_empty() {
                format!("-{name}")
            } else {
                format!("-{name} {value}")
            });
        }
        call!(PetscOptionsLeftRestore(
            std::ptr::null_mut(),
            &mut n,
            &mut names,
            &mut values
        ))?;
        Ok(out)
    }
}

/// Splits PETSc's one-line `-a 1 -b -c x` into one option per entry; a value never starts with `-`
/// followed by a letter, so negative numbers stay values.
fn split_options(all: &str) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for tok in all.split_whitespace() {
        let is_name =
            tok.starts_with('-') && tok[1..].starts_with(|c: char| c.is_ascii_alphabetic());
        match out.last_mut() {
            Some(last) if !is_name => {
                last.push(' ');
                last.push_str(tok);
            }
            _ => out.push(tok.to_string()),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn options_split_one_per_line() {
        let v = super::split_options("-ksp_type fgmres -ksp_rtol 1e-8 -ksp_monitor -shift -1.5 ");
        assert_eq!(
            v,
            [
                "-ksp_type fgmres",
                "-ksp_rtol 1e-8",
                "-ksp_monitor",
                "-shift -1.5"
            ]
        );
    }
}
