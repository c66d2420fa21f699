//! The configured skills: built-in names and skill files (`file:PATH`), read at start-up.
//!
//! Contract: every refusal names the `skills` field and, for a file, the file; a file is read up
//! to [`MAX_SKILL_FILE_BYTES`] only, so that a path naming something endless (a device, say,
//! from a recording replayed) is refused rather than read forever.

use std::io::Read;

use control_core::skill::file::SkillFile;
use control_core::skill::{builtin_skill, builtin_skills, Skill};

use super::{field_error, ConfigError, ServiceConfig};

/// Longest skill file read (bytes); one is a few hundred.
pub const MAX_SKILL_FILE_BYTES: u64 = 1 << 20;

impl ServiceConfig {
    /// The configured skills, in order: built-in names, and `file:PATH` entries, each a skill
    /// file (`control_core::skill::file`, as `service skill learn` writes) read at start-up,
    /// `PATH` relative to the working directory.
    pub fn skill_set(&self) -> Result<Vec<Skill>, ConfigError> {
        if self.skills.is_empty() {
            return Err(field_error("skills", "at least one skill is needed"));
        }
        let mut out: Vec<Skill> = Vec::new();
        for name in &self.skills {
            let skill = match name.strip_prefix("file:") {
                Some(path) => skill_from_file(path)?,
                None => builtin_skill(name).ok_or_else(|| {
                    let known: Vec<String> = builtin_skills()
                        .iter()
                        .map(|s| s.name().to_owned())
                        .collect();
                    field_error(
                        "skills",
                        format!(
                            "unknown skill `{name}` (built-in: {}; a learned skill is `file:PATH`)",
                            known.join(", ")
                        ),
                    )
                })?,
            };
            if out.iter().any(|s| s.name() == skill.name()) {
                return Err(field_error(
                    "skills",
                    format!("`{}` is listed twice", skill.name()),
                ));
            }
            out.push(skill);
        }
        Ok(out)
    }
}

/// The skill in the skill file at `path`; errors name the file and the field.
fn skill_from_file(path: &str) -> Result<Skill, ConfigError> {
    let cannot = |e: &dyn std::fmt::Display| {
        field_error("skills", format!("cannot read skill file {path}: {e}"))
    };
    let mut text = String::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(MAX_SKILL_FILE_BYTES + 1).read_to_string(&mut text))
        .map_err(|e| cannot(&e))?;
    if text.len() as u64 > MAX_SKILL_FILE_BYTES {
        return Err(cannot(&format!("longer than {MAX_SKILL_FILE_BYTES} bytes")));
    }
    SkillFile::parse(&text)
        .and_then(|f| f.skill())
        .map_err(|e| field_error("skills", format!("skill file {path}: {e}")))
}
