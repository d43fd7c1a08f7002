//! The scene's geometry: the cone of eqs. 27-29 and the vehicles' sizes, read from the launch
//! file's sections that own them ([safety] the cone, [guidance] the contact geometry, [view]
//! the vehicles' boxes), so the scene shows the cone safety enforces.

use perch_common::PipelineFile;
use std::path::PathBuf;

/// The geometry the scene is drawn with. Every field has the shipped launch file's value as
/// its default, so an absent key or section draws the arena's vehicles.
#[derive(Debug, Clone, PartialEq)]
pub struct Geometry {
    /// `[safety] cone_m`: the cone's slope m of H_b = m z_r + q (eq. 28).
    pub cone_m: f64,
    /// `[safety] cone_q`: the cone's offset q at touchdown, metres.
    pub cone_q: f64,
    /// `[safety] contact_z_r_m`: D_t - D_f of the rigid-body origins at contact, metres (the
    /// cone is evaluated on the gap above it, as safety does).
    pub contact_z_r_m: f64,
    /// The cone's floor near contact, metres: `[safety] platform_half_m - gear_half_m -
    /// platform_margin_m` (0 without a platform), as safety's.
    pub cone_floor_m: f64,
    /// `[safety] platform_half_m`: half the platform's side, metres.
    pub platform_half_m: f64,
    /// `[guidance] platform_height_m`: the platform's surface above the carrier's origin, m.
    pub platform_height_m: f64,
    /// `[guidance] gear_offset_m`: the follower's gear below its origin, metres.
    pub gear_offset_m: f64,
    /// `[view] target_size_m`: the carrier's box (x, y, z), metres.
    pub target_size_m: [f64; 3],
    /// `[view] follower_size_m`: the follower's box (x, y, z), metres.
    pub follower_size_m: [f64; 3],
}

impl Default for Geometry {
    fn default() -> Self {
        Self {
            cone_m: 0.5,
            cone_q: 0.1,
            contact_z_r_m: 0.17,
            cone_floor_m: 0.25 - 0.08 - 0.03,
            platform_half_m: 0.25,
            platform_height_m: 0.12,
            gear_offset_m: 0.05,
            target_size_m: [0.9, 0.9, 0.37],
            follower_size_m: [0.25, 0.25, 0.1],
        }
    }
}

/// A key the scene's geometry reads is not usable.
#[derive(Debug, thiserror::Error)]
#[error("{path}: in [{section}]: `{key}` {why}")]
pub struct GeometryError {
    /// The launch file.
    pub path: PathBuf,
    /// The section.
    pub section: &'static str,
    /// The key.
    pub key: &'static str,
    /// What was expected.
    pub why: &'static str,
}

impl Geometry {
    /// Reads the geometry from the launch file (each key's owner checks the rest of its
    /// section; here each key is checked for what the scene needs).
    pub fn load(file: &PipelineFile) -> Result<Self, GeometryError> {
        let d = Self::default();
        let err = |section, key, why| GeometryError {
            path: file.path.clone(),
            section,
            key,
            why,
        };
        let get = |section: &'static str, key: &'static str| {
            file.table.get(section).and_then(|s| s.get(key))
        };
        let num = |section: &'static str, key: &'static str, default: f64, min: f64| {
            let Some(v) = get(section, key) else {
                return Ok(default);
            };
            let x = v
                .as_float()
                .or_else(|| v.as_integer().map(|i| i as f64))
                .ok_or_else(|| err(section, key, "must be a number"))?;
            if !x.is_finite() || x < min {
                return Err(err(
                    section,
                    key,
                    "must be finite and not below its minimum",
                ));
            }
            Ok(x)
        };
        let size = |key: &'static str, default: [f64; 3]| {
            let Some(v) = get("view", key) else {
                return Ok(default);
            };
            let why = "must be three sizes in metres, each > 0 and finite";
            let a = v.as_array().ok_or_else(|| err("view", key, why))?;
            if a.len() != 3 {
                return Err(err("view", key, why));
            }
            let mut out = [0.0; 3];
            for (o, x) in out.iter_mut().zip(a) {
                *o = x
                    .as_float()
                    .or_else(|| x.as_integer().map(|i| i as f64))
                    .filter(|x| x.is_finite() && *x > 0.0)
                    .ok_or_else(|| err("view", key, why))?;
            }
            Ok(out)
        };
        let platform_half_m = num("safety", "platform_half_m", d.platform_half_m, 0.0)?;
        let gear_half_m = num("safety", "gear_half_m", 0.08, 0.0)?;
        let margin = num("safety", "platform_margin_m", 0.03, 0.0)?;
        Ok(Self {
            cone_m: num("safety", "cone_m", d.cone_m, 0.0)?,
            cone_q: num("safety", "cone_q", d.cone_q, 0.0)?,
            contact_z_r_m: num("safety", "contact_z_r_m", d.contact_z_r_m, f64::MIN)?,
            cone_floor_m: if platform_half_m > 0.0 {
                (platform_half_m - gear_half_m - margin).max(0.0)
            } else {
                0.0
            },
            platform_half_m,
            platform_height_m: num("guidance", "platform_height_m", d.platform_height_m, 0.0)?,
            gear_offset_m: num("guidance", "gear_offset_m", d.gear_offset_m, 0.0)?,
            target_size_m: size("target_size_m", d.target_size_m)?,
            follower_size_m: size("follower_size_m", d.follower_size_m)?,
        })
    }

    /// H_b (eq. 28) at `z_r`, D_t - D_f of the rigid-body origins: `m (z_r - contact_z_r) + q`
    /// on the gap above contact, never below the platform's floor (as safety evaluates it).
    pub fn h_b(&self, z_r: f64) -> f64 {
        (self.cone_m * (z_r - self.contact_z_r_m) + self.cone_q).max(self.cone_floor_m)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::float_cmp)]
mod tests {
    use super::*;

    fn load(text: &str) -> Result<Geometry, GeometryError> {
        Geometry::load(&PipelineFile::parse(PathBuf::from("p.toml"), text).unwrap())
    }

    #[test]
    fn the_shipped_cone_and_its_floor() {
        let g = load("").unwrap();
        assert_eq!(g, Geometry::default());
        // 1.5 m gap: 0.5 * 1.5 + 0.1
        assert!((g.h_b(1.5 + 0.17) - 0.85).abs() < 1e-12);
        // at contact: q (0.1) is below the floor (0.25 - 0.08 - 0.03)
        assert!((g.h_b(0.17) - 0.14).abs() < 1e-12);
    }

    #[test]
    fn keys_are_read_from_their_owners_and_checked() {
        let g = load(
            "[safety]\ncone_m = 1\ncone_q = 0.2\nplatform_half_m = 0.0\n[view]\ntarget_size_m = [1, 1, 0.5]\n",
        )
        .unwrap();
        assert_eq!((g.cone_m, g.cone_q, g.cone_floor_m), (1.0, 0.2, 0.0));
        assert_eq!(g.target_size_m, [1.0, 1.0, 0.5]);
        let e = load("[view]\nfollower_size_m = [1, 2]\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("follower_size_m") && e.contains("three sizes"),
            "{e}"
        );
        let e = load("[safety]\ncone_m = \"steep\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("[safety]") && e.contains("cone_m"), "{e}");
    }
}
