//! Loading a device vendor's own shared library at run time, for plugins that wrap one (the DHD
//! SDK of the Omega 3, OpenHaptics HD of the Phantom Omni): the plugin file always loads, and
//! only enumerating or opening a device needs the vendor library.

use std::path::{Path, PathBuf};

use libloading::Library;

use crate::{Error, Result};

/// Where a plugin looks for its vendor library and what it tells the user when it is missing.
#[derive(Debug, Clone, Copy)]
pub struct VendorLibrary<'a> {
    /// The plugin's name, the first word of every error (`"omega3"`).
    pub plugin: &'a str,
    /// What the library is, as the user knows it (`"Force Dimension's DHD library"`).
    pub description: &'a str,
    /// The environment variable that names the file (`"HAPTIX_DHD_LIB"`).
    pub env_var: &'a str,
    /// The file names tried on the system library search path, the usual one first.
    pub defaults: &'a [&'a str],
    /// How to install it (`"Install the Force Dimension SDK"`).
    pub install_hint: &'a str,
}

impl VendorLibrary<'_> {
    /// Loads the library from `explicit` (a device config's `library`), else the file
    /// [`env_var`](Self::env_var) names, else the first of [`defaults`](Self::defaults) that
    /// loads. The error ([`Error::NotFound`]) names every file tried with the loader's reason,
    /// where the names came from, and the variable and config key that override them.
    pub fn load(&self, explicit: Option<&Path>) -> Result<(Library, PathBuf)> {
        let (paths, from): (Vec<PathBuf>, &str) = match explicit {
            Some(p) => (vec![p.to_path_buf()], "the device config's `library`"),
            None => match std::env::var_os(self.env_var) {
                Some(v) if !v.is_empty() => (vec![PathBuf::from(v)], self.env_var),
                _ => (
                    self.defaults.iter().map(PathBuf::from).collect(),
                    "the library search path (LD_LIBRARY_PATH, ld.so.conf)",
                ),
            },
        };
        let mut tried = Vec::new();
        for p in paths {
            // SAFETY: loading a shared library runs its initialisers; the file is the vendor
            // library the user named (config or environment) or the system's copy of it, trusted
            // like any device driver.
            match unsafe { Library::new(&p) } {
                Ok(lib) => return Ok((lib, p)),
                Err(e) => tried.push(format!("{}: {}", p.display(), super::loader::chain(&e))),
            }
        }
        let usual = self
            .defaults
            .first()
            .copied()
            .unwrap_or("the vendor library");
        Err(Error::NotFound(format!(
            "{}: {} ({usual}) could not be loaded from {from}: {}. {} and put its lib folder on \
             LD_LIBRARY_PATH, or set {}=/path/to/{usual} (or `library = \"/path/to/{usual}\"` in \
             the device config)",
            self.plugin,
            self.description,
            tried.join("; "),
            self.install_hint,
            self.env_var,
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FAKE: VendorLibrary<'static> = VendorLibrary {
        plugin: "fake",
        description: "the Fake SDK",
        env_var: "HAPTIX_TEST_FAKE_VENDOR_LIB",
        defaults: &[
            "libhaptix-no-such-vendor.so",
            "libhaptix-no-such-vendor.so.2",
        ],
        install_hint: "Install the Fake SDK",
    };

    #[test]
    fn a_missing_library_names_every_file_tried_and_the_overrides() {
        let e = FAKE.load(None).unwrap_err();
        let msg = e.to_string();
        assert_eq!(e.kind(), crate::ErrorKind::NotFound);
        for part in [
            "fake: the Fake SDK (libhaptix-no-such-vendor.so)",
            "libhaptix-no-such-vendor.so.2:",
            "the library search path",
            "HAPTIX_TEST_FAKE_VENDOR_LIB=/path/to/libhaptix-no-such-vendor.so",
            "`library = ",
        ] {
            assert!(msg.contains(part), "`{part}` missing from: {msg}");
        }
        let e = FAKE
            .load(Some(Path::new("/nonexistent/libfake.so")))
            .unwrap_err();
        assert!(e.to_string().contains("/nonexistent/libfake.so:"), "{e}");
        // dlerror's reason is kept, not only libloading's "dlopen failed".
        assert!(e.to_string().contains("No such file or directory"), "{e}");
        assert!(
            e.to_string().contains("the device config's `library`"),
            "{e}"
        );
    }

    #[test]
    fn a_file_that_is_not_a_library_is_refused_with_the_loader_reason() {
        let dir = std::env::temp_dir().join(format!("haptix-vendor-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("libfake.so");
        std::fs::write(&f, b"not an ELF file").unwrap();
        let e = FAKE.load(Some(&f)).unwrap_err();
        std::fs::remove_dir_all(&dir).ok();
        assert!(e.to_string().contains(&format!("{}:", f.display())), "{e}");
        let msg = e.to_string();
        assert!(
            msg.contains("invalid ELF header") || msg.contains("file too short"),
            "{e}"
        );
    }
}
