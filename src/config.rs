//! Validated, derived job settings: what the raw [`crate::cli`] arguments mean once checked.
//! Every error names the flag and what was expected.

use std::path::PathBuf;

use crate::cli::{
    DataTermArg, ExtractArgs, InputArgs, MaterialArgs, Method, NormalsArg, RawArgs, RunArgs,
    SubvoxelArg, ThresholdArg, TuningArgs,
};
use crate::materials::{self, Material};
use crate::pipeline::{Driver, PipelineError, Progress, ProgressMode};
use crate::stage::edges::{Normals, Subvoxel};
use crate::stage::energy::DataTerm;
use crate::volume::{DType, OpenOptions};

/// A flag whose value is not what it should be.
#[derive(Debug, thiserror::Error)]
#[error("{flag}: {message}")]
pub struct ConfigError {
    pub flag: String,
    pub message: String,
}

pub fn flag_error(flag: &str, message: impl Into<String>) -> ConfigError {
    ConfigError {
        flag: flag.to_string(),
        message: message.into(),
    }
}

/// Parses `A,B,C` (three numbers, or one repeated when `allow_single`).
pub fn parse_triple<T: std::str::FromStr + Copy>(
    flag: &str,
    s: &str,
    what: &str,
    allow_single: bool,
) -> Result<[T; 3], ConfigError> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let bad = || flag_error(flag, format!("expected {what}, got '{s}'"));
    let vals: Vec<T> = parts
        .iter()
        .map(|p| p.parse::<T>().map_err(|_| bad()))
        .collect::<Result<_, _>>()?;
    match vals.len() {
        3 => Ok([vals[0], vals[1], vals[2]]),
        1 if allow_single => Ok([vals[0]; 3]),
        _ => Err(bad()),
    }
}

/// The default brick core: large enough that halos cost little, small enough that a few
/// bricks per thread stay in a bounded, cache-friendly amount of memory.
pub const DEFAULT_BRICK: [u64; 3] = [128, 128, 128];

/// How a job runs.
#[derive(Clone, Debug)]
pub struct RunConfig {
    pub brick: [u64; 3],
    pub threads: usize,
    pub progress: ProgressMode,
    /// Bytes of anonymous memory the job may use (`--memory-limit`).
    pub memory_limit: u64,
}

/// Parses a size: a number of bytes with an optional binary suffix K, M, G, T (also KB,
/// KiB, …), e.g. `4G`, `1.5G`, `512M`.
pub fn parse_size(flag: &str, s: &str) -> Result<u64, ConfigError> {
    let t = s.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    let mult: u64 = match unit.trim().to_ascii_uppercase().as_str() {
        "" | "B" => 1,
        "K" | "KB" | "KIB" => 1 << 10,
        "M" | "MB" | "MIB" => 1 << 20,
        "G" | "GB" | "GIB" => 1 << 30,
        "T" | "TB" | "TIB" => 1 << 40,
        _ => {
            return Err(flag_error(
                flag,
                format!("expected a size such as 4G, 512M or 1073741824, got '{s}'"),
            ));
        }
    };
    match num.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v * (mult as f64) < 1.8e19 => {
            Ok((v * mult as f64) as u64)
        }
        _ => Err(flag_error(
            flag,
            format!("expected a positive size such as 4G, 512M or 1073741824, got '{s}'"),
        )),
    }
}

/// The default memory limit: half of the machine's RAM (MemTotal in /proc/meminfo),
/// 4 GiB where that cannot be read.
pub fn default_memory_limit() -> u64 {
    std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("MemTotal:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse::<u64>().ok())
        })
        .map_or(4 << 30, |kb| kb * 1024 / 2)
}

/// The smallest `--memory-limit` ctmesh accepts.
pub const MIN_MEMORY_LIMIT: u64 = 64 << 20;

impl RunConfig {
    pub fn from_args(a: &RunArgs) -> Result<RunConfig, ConfigError> {
        let brick = match &a.brick {
            None => DEFAULT_BRICK,
            Some(s) => {
                let b: [u64; 3] =
                    parse_triple("--brick", s, "a positive edge length N or X,Y,Z", true)?;
                if b.contains(&0) {
                    return Err(flag_error(
                        "--brick",
                        format!("edge lengths must be positive, got '{s}'"),
                    ));
                }
                b
            }
        };
        let threads = match a.threads {
            Some(0) => return Err(flag_error("--threads", "expected at least 1 thread, got 0")),
            Some(n) if n > 1024 => {
                return Err(flag_error(
                    "--threads",
                    format!("expected at most 1024 threads, got {n}"),
                ));
            }
            Some(n) => n,
            None => 0,
        };
        let progress = if a.quiet {
            ProgressMode::Quiet
        } else {
            a.progress
        };
        let memory_limit = match &a.memory_limit {
            None => default_memory_limit(),
            Some(s) => {
                let m = parse_size("--memory-limit", s)?;
                if m < MIN_MEMORY_LIMIT {
                    return Err(flag_error(
                        "--memory-limit",
                        format!("expected at least 64M, got '{s}'"),
                    ));
                }
                m
            }
        };
        Ok(RunConfig {
            brick,
            threads,
            progress,
            memory_limit,
        })
    }

    /// The bytes the bricks in flight may take: half the memory limit.
    pub fn brick_budget(&self) -> u64 {
        self.memory_limit / 2
    }

    pub fn driver(&self) -> Result<Driver, PipelineError> {
        Ok(Driver::new(self.threads, Progress::new(self.progress))?
            .with_brick_budget(Some(self.brick_budget())))
    }
}

/// Reader options from the input flags.
pub fn open_options(a: &RawArgs) -> Result<OpenOptions, ConfigError> {
    let dims = match &a.dims {
        None => None,
        Some(s) => {
            let d: [i64; 3] =
                parse_triple("--dims", s, "three positive whole numbers X,Y,Z", false)?;
            if d.iter().any(|&v| v <= 0) {
                return Err(flag_error(
                    "--dims",
                    format!("every size must be positive, got '{s}'"),
                ));
            }
            Some(d.map(|v| v as u64))
        }
    };
    let dtype = match &a.dtype {
        None => None,
        Some(s) => Some(DType::parse(s).ok_or_else(|| {
            flag_error(
                "--dtype",
                format!("expected one of u8, i8, u16, i16, u32, i32, f32, f64, got '{s}'"),
            )
        })?),
    };
    let spacing = match &a.spacing {
        None => None,
        Some(s) => {
            let v: [f64; 3] =
                parse_triple("--spacing", s, "three positive numbers SX,SY,SZ", false)?;
            if v.iter().any(|x| !(x.is_finite() && *x > 0.0)) {
                return Err(flag_error(
                    "--spacing",
                    format!("expected three positive numbers, got '{s}'"),
                ));
            }
            Some(v)
        }
    };
    let origin = match &a.origin {
        None => None,
        Some(s) => {
            let v: [f64; 3] = parse_triple("--origin", s, "three numbers OX,OY,OZ", false)?;
            if v.iter().any(|x| !x.is_finite()) {
                return Err(flag_error(
                    "--origin",
                    format!("expected three finite numbers, got '{s}'"),
                ));
            }
            Some(v)
        }
    };
    Ok(OpenOptions {
        dims,
        dtype,
        spacing,
        origin,
        big_endian: a.big_endian,
        cache_dir: a.cache_dir.clone(),
    })
}

/// The mesh file forms, chosen by the extension of `-o`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshFormat {
    Ply,
    Vtp,
    Obj,
    Stl,
    /// `.3mf`: one object per material, the STL's solids in one package.
    ThreeMf,
}

/// The pre-smoothing of Step 1's gradients (`--smooth`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Smoothing {
    /// Chosen from the scan's noise (the flag absent):
    /// [`crate::stage::edges::smooth::auto_width`].
    Auto,
    /// None (`--smooth 0`).
    Off,
    /// A Gaussian of this width in voxels.
    Width(f64),
}

/// Everything `ctmesh extract` needs, checked.
#[derive(Clone, Debug)]
pub struct ExtractConfig {
    pub input: PathBuf,
    pub open: OpenOptions,
    pub run: RunConfig,
    pub materials: Vec<Material>,
    /// Not errors: overlapping material ranges.
    pub warnings: Vec<String>,
    /// `--materials auto`: `materials` are to be suggested from the volume
    /// ([`crate::commands::extract::suggest_materials`]) before the job runs.
    pub auto_materials: bool,
    pub output: Option<(PathBuf, MeshFormat)>,
    pub ascii: bool,
    /// `--colors`: a PLY with the material pair's colour per face.
    pub colors: bool,
    /// `--stl-materials`: the materials whose STL is written (default: all), in that order.
    pub stl_materials: Option<Vec<u8>>,
    pub edge_points: Option<PathBuf>,
    pub labels: Option<PathBuf>,
    pub method: Method,
    pub psf: Option<f64>,
    /// `--smooth`: the pre-smoothing of Step 1's gradients.
    pub smooth: Smoothing,
    /// `--curvature-correction` ([`crate::stage::implicit`], "Curvature").
    pub curvature_correction: bool,
    pub paper_thresholds: bool,
    pub subvoxel: Subvoxel,
    pub normals: Normals,
    pub data_term: DataTerm,
    pub lambda: f64,
    pub max_steps: u32,
    /// `--floor values`: unsupported components relabelled ([`crate::stage::topology`]).
    pub value_floor: bool,
    /// `--work-dir`, `--resume`.
    pub work_dir: Option<PathBuf>,
    pub resume: bool,
    /// `--report DIR`: the job report's folder ([`crate::report`]).
    pub report: Option<PathBuf>,
    /// `--truth`: a phantom's truth for the report.
    pub truth: Option<PathBuf>,
}

/// Checks an output path given with `flag`: its extension is one of `exts` (returned,
/// lower case) and its folder exists.
fn output_path(
    flag: &str,
    p: &std::path::Path,
    exts: &[&'static str],
) -> Result<&'static str, ConfigError> {
    let ext = p
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let Some(&found) = exts.iter().find(|e| ext.as_deref() == Some(**e)) else {
        let list: Vec<String> = exts.iter().map(|e| format!(".{e}")).collect();
        let list = match list.split_last() {
            Some((last, rest)) if !rest.is_empty() => format!("{} or {last}", rest.join(", ")),
            _ => list.join(""),
        };
        return Err(flag_error(
            flag,
            format!("{}: expected a {list} file", p.display()),
        ));
    };
    match p.parent() {
        Some(d) if !d.as_os_str().is_empty() && !d.is_dir() => Err(flag_error(
            flag,
            format!("{}: the folder {} does not exist", p.display(), d.display()),
        )),
        _ => Ok(found),
    }
}

/// Checks a report folder given with `flag`: if it exists, it is a folder.
pub fn report_dir(flag: &str, d: &std::path::Path) -> Result<(), ConfigError> {
    if d.exists() && !d.is_dir() {
        return Err(flag_error(
            flag,
            format!("{}: exists and is not a folder", d.display()),
        ));
    }
    Ok(())
}

/// `--stl-materials NAME,…`: material names, each once, as indices into `materials`.
fn stl_materials(list: &str, materials: &[Material]) -> Result<Vec<u8>, ConfigError> {
    let mut out: Vec<u8> = Vec::new();
    for name in list.split(',').map(str::trim) {
        let Some(j) = materials.iter().position(|m| m.name == name) else {
            let known: Vec<&str> = materials.iter().map(|m| m.name.as_str()).collect();
            return Err(flag_error(
                "--stl-materials",
                format!(
                    "'{name}' is not a material of the job (expected names among {})",
                    known.join(", ")
                ),
            ));
        };
        if out.contains(&(j as u8)) {
            return Err(flag_error(
                "--stl-materials",
                format!("'{name}' is given twice"),
            ));
        }
        out.push(j as u8);
    }
    Ok(out)
}

/// `--materials auto`: the materials `ctmesh info` suggests ([`crate::suggest`]), found by
/// `extract` on the volume before the job. The literal word; a file named so is `./auto`.
pub const AUTO: &str = "auto";

/// Whether `--materials` is [`AUTO`].
pub fn auto_materials(m: &MaterialArgs) -> bool {
    m.materials_file.as_deref() == Some(std::path::Path::new(AUTO))
}

/// The materials of `-m` flags and `--materials FILE.toml` (not [`AUTO`]: see
/// [`auto_materials`]), the file's first; not yet validated (see [`materials::validate`]).
pub fn read_materials(m: &MaterialArgs) -> anyhow::Result<Vec<Material>> {
    let mut ms = match &m.materials_file {
        Some(p) => materials::read_file(p)?,
        None => Vec::new(),
    };
    for f in &m.materials {
        ms.push(materials::parse_flag(f)?);
    }
    Ok(ms)
}

impl ExtractConfig {
    pub fn from_args(a: &ExtractArgs) -> anyhow::Result<ExtractConfig> {
        let mut cfg = ExtractConfig::for_phases(
            &a.input,
            &a.materials,
            &a.tuning,
            RunConfig::from_args(&a.run)?,
        )?;
        let output = match &a.output {
            None => None,
            Some(p) => {
                let f = match output_path("-o/--output", p, &["ply", "vtp", "obj", "stl", "3mf"])? {
                    "ply" => MeshFormat::Ply,
                    "vtp" => MeshFormat::Vtp,
                    "obj" => MeshFormat::Obj,
                    "3mf" => MeshFormat::ThreeMf,
                    _ => MeshFormat::Stl,
                };
                Some((p.clone(), f))
            }
        };
        if output.is_none() && a.edge_points.is_none() && a.labels.is_none() && a.report.is_none() {
            return Err(flag_error(
                "-o/--output",
                "nothing to write: give -o OUTPUT (or --edge-points / --labels / --report)",
            )
            .into());
        }
        if let Some(d) = &a.report {
            report_dir("--report", d)?;
        }
        if let Some(p) = &a.edge_points {
            output_path("--edge-points", p, &["ply"])?;
        }
        if let Some(p) = &a.labels {
            output_path("--labels", p, &["nrrd"])?;
        }
        let format = output.as_ref().map(|o| o.1);
        if a.colors && format != Some(MeshFormat::Ply) {
            return Err(flag_error(
                "--colors",
                "face colours are written into a .ply output: give -o OUT.ply",
            )
            .into());
        }
        if let Some(list) = &a.stl_materials {
            if format != Some(MeshFormat::Stl) {
                return Err(flag_error(
                    "--stl-materials",
                    "chooses the solids of a .stl output: give -o DIR/OUT.stl",
                )
                .into());
            }
            cfg.stl_materials = Some(stl_materials(list, &cfg.materials)?);
        }
        cfg.output = output;
        cfg.ascii = a.ascii;
        cfg.colors = a.colors;
        cfg.edge_points = a.edge_points.clone();
        cfg.labels = a.labels.clone();
        cfg.method = a.method;
        cfg.work_dir = a.job.work_dir.clone();
        cfg.resume = a.job.resume;
        cfg.report = a.report.clone();
        cfg.truth = a.truth.clone();
        Ok(cfg)
    }

    /// The settings the method's phases need — input, materials, tuning, run — checked as
    /// `extract` checks them, with no outputs, the edge method and no work folder
    /// (`ctmesh slice` runs the phases this way).
    pub fn for_phases(
        input: &InputArgs,
        materials: &MaterialArgs,
        t: &TuningArgs,
        run: RunConfig,
    ) -> anyhow::Result<ExtractConfig> {
        let open = open_options(&input.raw)?;
        let auto = auto_materials(materials);
        let (ms, warnings) = if auto {
            if !materials.materials.is_empty() {
                return Err(flag_error(
                    "--materials",
                    "auto takes no -m flags: give either --materials auto or the -m flags",
                )
                .into());
            }
            (Vec::new(), Vec::new())
        } else {
            let ms = read_materials(materials)?;
            let warnings = materials::validate(&ms)?;
            (ms, warnings)
        };
        let positive = |flag: &str, v: Option<f64>, max: f64| -> Result<Option<f64>, ConfigError> {
            match v {
                Some(x) if !(x.is_finite() && x > 0.0 && x <= max) => Err(flag_error(
                    flag,
                    format!("expected a width in voxels in (0, {max}], got {x}"),
                )),
                v => Ok(v),
            }
        };
        let psf = positive("--psf", t.psf, 16.0)?;
        let smooth = match t.smooth {
            None => Smoothing::Auto,
            Some(0.0) => Smoothing::Off,
            Some(x) if x.is_finite() && x > 0.0 && x <= crate::stage::edges::MAX_SMOOTH => {
                Smoothing::Width(x)
            }
            Some(x) => {
                return Err(flag_error(
                    "--smooth",
                    format!(
                        "expected 0 (no pre-smoothing) or a width in voxels in (0, {}], got {x}",
                        crate::stage::edges::MAX_SMOOTH
                    ),
                )
                .into());
            }
        };
        if !(t.lambda.is_finite() && t.lambda >= 0.0) {
            return Err(flag_error(
                "--lambda",
                format!("expected a finite number ≥ 0, got {}", t.lambda),
            )
            .into());
        }
        if t.max_steps > 64 {
            return Err(flag_error(
                "--max-steps",
                format!("expected at most 64, got {}", t.max_steps),
            )
            .into());
        }
        Ok(ExtractConfig {
            input: input.input.clone(),
            open,
            run,
            materials: ms,
            warnings,
            auto_materials: auto,
            output: None,
            ascii: false,
            colors: false,
            stl_materials: None,
            edge_points: None,
            labels: None,
            method: Method::Edge,
            psf,
            smooth,
            curvature_correction: t.curvature_correction,
            paper_thresholds: t.thresholds == ThresholdArg::Paper,
            subvoxel: match t.subvoxel {
                SubvoxelArg::Gaussian => Subvoxel::Gaussian,
                SubvoxelArg::ZeroCrossing => Subvoxel::ZeroCrossing,
                SubvoxelArg::Parabola => Subvoxel::Parabola,
            },
            normals: match t.normals {
                NormalsArg::Gradient => Normals::Gradient,
                NormalsArg::Paper => Normals::Paper,
            },
            data_term: match t.data_term {
                DataTermArg::Robust => DataTerm::Robust,
                DataTermArg::Paper => DataTerm::Paper,
            },
            lambda: t.lambda,
            max_steps: t.max_steps,
            value_floor: t.floor == crate::cli::FloorArg::Values,
            work_dir: None,
            resume: false,
            report: None,
            truth: None,
        })
    }

    /// Whether the job builds the per-material solids, which need the box closure of the
    /// contouring: for a solids output (STL, 3MF), or for a report (its volumes and
    /// components are the solids'); no other output reads it.
    pub fn writes_solids(&self) -> bool {
        matches!(
            self.output,
            Some((_, MeshFormat::Stl | MeshFormat::ThreeMf))
        ) || self.report.is_some()
    }

    /// Every setting that shapes the result, as flag → value, for a job's manifest: a
    /// resume with any of them changed is refused. Outputs, threads, progress and the
    /// memory limit are not among them (none changes a byte of the result).
    pub fn job_parameters(&self) -> std::collections::BTreeMap<String, String> {
        let mut p = std::collections::BTreeMap::new();
        let mut put = |k: &str, v: String| {
            p.insert(k.to_string(), v);
        };
        let ms: Vec<String> = self
            .materials
            .iter()
            .map(|m| format!("{}={}+-{}", m.name, m.value, m.tol))
            .collect();
        put("--material", ms.join(" "));
        put("--method", format!("{:?}", self.method).to_lowercase());
        put("--brick", format!("{:?}", self.run.brick));
        let opt = |v: Option<f64>| v.map_or("(not given)".to_string(), |x| x.to_string());
        put("--psf", opt(self.psf));
        put(
            "--smooth",
            match self.smooth {
                Smoothing::Auto => "auto".to_string(),
                Smoothing::Off => "0".to_string(),
                Smoothing::Width(x) => x.to_string(),
            },
        );
        if self.curvature_correction {
            put("--curvature-correction", "on".into());
        }
        put(
            "--thresholds",
            if self.paper_thresholds {
                "paper"
            } else {
                "blur"
            }
            .into(),
        );
        put("--subvoxel", format!("{:?}", self.subvoxel));
        put("--normals", format!("{:?}", self.normals));
        put("--data-term", format!("{:?}", self.data_term));
        put("--lambda", self.lambda.to_string());
        put("--max-steps", self.max_steps.to_string());
        put(
            "--floor",
            if self.value_floor { "values" } else { "none" }.into(),
        );
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triples_parse_and_errors_name_the_flag() {
        assert_eq!(
            parse_triple::<u64>("--brick", "16", "n", true).unwrap(),
            [16, 16, 16]
        );
        assert_eq!(
            parse_triple::<u64>("--brick", "17,23,31", "n", true).unwrap(),
            [17, 23, 31]
        );
        let e = parse_triple::<u64>("--dims", "16", "X,Y,Z", false).unwrap_err();
        assert_eq!(e.to_string(), "--dims: expected X,Y,Z, got '16'");
        assert!(parse_triple::<f64>("--spacing", "1,a,1", "x", false).is_err());
    }
}
