//! Raw command-line arguments, as clap parses them. Nothing here is validated beyond its
//! syntax; [`crate::config`] derives the job settings from it.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use crate::pipeline::ProgressMode;

#[derive(Debug, Parser)]
#[command(
    name = "ctmesh",
    version = crate::VERSION,
    about = "Multi-material interface meshes from industrial CT volumes",
    long_about = "Multi-material interface meshes from industrial CT volumes.

ctmesh finds the interfaces between materials (air, aluminium, steel, plastic, ...) in a CT \
volume and writes them as one polygon mesh with the material on each side of every face, by \
the edge-based method of Ohtake & Suzuki. The main job:

    ctmesh extract INPUT -m NAME=VALUE+-TOL [-m ...] -o OUT.ply

'ctmesh info INPUT' suggests the -m flags from the histogram; 'ctmesh demo' runs the whole \
job on a synthetic volume. Each subcommand's options are on its own page, ctmesh-NAME(1), \
and in 'ctmesh NAME --help'."
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Describe a volume: dims, type, spacing, value range, histogram, suggested materials.
    Info(InfoArgs),
    /// Write a synthetic CT volume with known truth (NRRD plus OUT.truth.json).
    Phantom(PhantomArgs),
    /// Extract the interfaces between materials as a multi-material mesh.
    Extract(ExtractArgs),
    /// Make a phantom and run the whole job on it.
    Demo(DemoArgs),
    /// One slice as a PNG: CT values, edge-points and the extracted interfaces crossing it.
    Slice(SliceArgs),
    /// A multi-material mesh as a PNG, by a software rasterizer (no GPU, no display).
    Render(RenderArgs),
    /// A report on a multi-material mesh: materials, closed components, the comparison with
    /// ISO50, pictures (report.json, report.html, components.csv).
    Report(ReportArgs),
    /// Print the shell completion script for bash, zsh, fish, elvish or powershell.
    Completions(CompletionsArgs),
    /// Print a man page (ctmesh(1), or ctmesh-SUBCOMMAND(1)), or write them all with --dir.
    Man(ManArgs),
}

/// How to read the input: its path, and for headerless raw files their description.
#[derive(Debug, Args, Clone)]
pub struct InputArgs {
    /// Input volume: .nrrd/.nhdr, .mha/.mhd, .tif/.tiff, .raw/.vol (with --dims and
    /// --dtype), .vgi, .pcr, .xtekct, .dcm, a SkyScan _rec.log, or a folder: TIFF, PNG, BMP,
    /// JPEG or DICOM slices, a SkyScan reconstruction, a Zarr array or OME-Zarr image.
    pub input: PathBuf,
    #[command(flatten)]
    pub raw: RawArgs,
}

/// How to read a volume besides its path: for headerless raw files their description, and
/// where decoded caches go.
#[derive(Debug, Args, Clone, Default)]
pub struct RawArgs {
    /// Raw volumes: size as X,Y,Z.
    #[arg(long, value_name = "X,Y,Z")]
    pub dims: Option<String>,
    /// Raw volumes: voxel type.
    #[arg(long, value_name = "u8|i8|u16|i16|u32|i32|f32|f64")]
    pub dtype: Option<String>,
    /// Raw volumes: voxel spacing as SX,SY,SZ (default 1,1,1).
    #[arg(long, value_name = "SX,SY,SZ")]
    pub spacing: Option<String>,
    /// Raw volumes: position of voxel (0,0,0) as OX,OY,OZ (default 0,0,0).
    #[arg(long, value_name = "OX,OY,OZ", allow_hyphen_values = true)]
    pub origin: Option<String>,
    /// Raw volumes: multi-byte voxels are big endian.
    #[arg(long)]
    pub big_endian: bool,
    /// Folder for decoded caches of compressed inputs (default: the system temporary folder).
    #[arg(long, value_name = "DIR")]
    pub cache_dir: Option<PathBuf>,
}

/// How to run: bricks, threads, progress.
#[derive(Debug, Args, Clone)]
pub struct RunArgs {
    /// Brick core edge length N, or X,Y,Z.
    #[arg(long, value_name = "N|X,Y,Z")]
    pub brick: Option<String>,
    /// Worker threads (default: one per core).
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// Progress display: bars on a terminal, JSON lines on stderr for servers, or none.
    #[arg(long, value_enum, default_value = "auto")]
    pub progress: ProgressMode,
    /// Print nothing but errors.
    #[arg(long, short)]
    pub quiet: bool,
    /// Memory for bricks in flight, caches and global structures, e.g. 4G, 512M (default:
    /// half of the machine's RAM). Counted as anonymous memory; mapped input pages are
    /// the kernel's to drop.
    #[arg(long, value_name = "SIZE")]
    pub memory_limit: Option<String>,
}

/// A resumable job.
#[derive(Debug, Args)]
pub struct JobArgs {
    /// Folder for the job's manifest and checkpoints (created if absent). An interrupted
    /// job goes on with --resume; without --work-dir a temporary folder is used and removed.
    #[arg(long, value_name = "DIR")]
    pub work_dir: Option<PathBuf>,
    /// Go on with the job in --work-dir: finished work is taken from its checkpoints.
    #[arg(long, requires = "work_dir")]
    pub resume: bool,
}

#[derive(Debug, Args)]
pub struct InfoArgs {
    #[command(flatten)]
    pub input: InputArgs,
    #[command(flatten)]
    pub run: RunArgs,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub pictures: HistogramArgs,
}

#[derive(Debug, Args)]
pub struct PhantomArgs {
    /// Which phantom (see `ctmesh phantom --list`).
    #[arg(required_unless_present = "list")]
    pub name: Option<String>,
    /// Output NRRD; the truth goes to OUT.truth.json beside it.
    #[arg(short, long, required_unless_present = "list")]
    pub output: Option<PathBuf>,
    /// Volume size X,Y,Z (default depends on the phantom).
    #[arg(long, value_name = "X,Y,Z")]
    pub size: Option<String>,
    /// Seed of the noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Gaussian PSF width in voxels (default depends on the phantom).
    #[arg(long, value_name = "SIGMA", allow_negative_numbers = true)]
    pub psf: Option<f64>,
    /// Noise standard deviation as a fraction of the smallest contrast (default depends on the phantom).
    #[arg(long, value_name = "FRACTION", allow_negative_numbers = true)]
    pub noise: Option<f64>,
    /// List the phantoms and exit.
    #[arg(long)]
    pub list: bool,
    #[command(flatten)]
    pub run: RunArgs,
}

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Folder for the demo's files.
    #[arg(long, default_value = "ctmesh-demo")]
    pub dir: PathBuf,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Surface determination method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Method {
    /// Ohtake & Suzuki's edge-based method.
    Edge,
    /// The conventional ISO50 isosurface, midway between adjacent material values.
    Iso,
}

/// Hysteresis thresholds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ThresholdArg {
    /// Following the blur (`--psf`, or estimated from the edge profiles).
    Blur,
    /// The paper's `T_g = min|Δm|/(2d)`.
    Paper,
}

/// Sub-voxel edge position.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SubvoxelArg {
    /// Maximum of the Gaussian through the three |g| samples (Catmull-Rom gradients).
    Gaussian,
    /// Zero of eᵀHe along the gradient line.
    ZeroCrossing,
    /// The paper's parabola (with METHOD.md's corrected sign).
    Parabola,
}

/// Edge normals.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum NormalsArg {
    /// e(p) from fourth-order central differences.
    Gradient,
    /// The paper's ∇(eᵀHe).
    Paper,
}

/// Data term of the graph-cut.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum DataTermArg {
    /// Tolerates drifting material values; reads thin parts from their ridge.
    Robust,
    /// The paper's range test.
    Paper,
}

/// Which components of the labels are kept.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FloorArg {
    /// Those the CT values support (ISO50's topology as the floor).
    Values,
    /// Every component the graph-cut makes (the method as published).
    None,
}

#[derive(Debug, Args)]
pub struct ExtractArgs {
    #[command(flatten)]
    pub input: InputArgs,
    #[command(flatten)]
    pub materials: MaterialArgs,
    /// Output mesh: .ply (multi-material), .vtp (VTK XML PolyData for ParaView, the
    /// materials as cell arrays), .obj (a group per material pair), .stl (one closed solid
    /// per material, NAME.stl beside OUT.stl) or .3mf (those solids as one object per
    /// material in one file).
    #[arg(short, long, value_name = "OUTPUT")]
    pub output: Option<PathBuf>,
    /// Write the PLY as text.
    #[arg(long)]
    pub ascii: bool,
    /// With a .ply output: also red, green, blue per face, the colour of its material pair
    /// (the colours of ctmesh render), for MeshLab and other viewers.
    #[arg(long)]
    pub colors: bool,
    /// With a .stl output: write only these materials' solids (default: every material's).
    #[arg(long, value_name = "NAME,NAME,...")]
    pub stl_materials: Option<String>,
    /// Also write the kept edge-points: a PLY of vertices with normals, |g| and side labels.
    #[arg(long, value_name = "E.ply")]
    pub edge_points: Option<PathBuf>,
    /// Also write the uint8 label volume on the input grid.
    #[arg(long, value_name = "L.nrrd")]
    pub labels: Option<PathBuf>,
    /// Surface determination method.
    #[arg(long, value_enum, default_value = "edge")]
    pub method: Method,
    /// Also write a report of the job into DIR (created if absent): report.json,
    /// report.html and components.csv — per material volume, interface areas and closed
    /// components (pores, inclusions), the job's figures per stage, the comparison with
    /// ISO50 on the same volume, pictures. Holds the mesh (as closed solids) and ISO50's in
    /// memory.
    #[arg(long, value_name = "DIR")]
    pub report: Option<PathBuf>,
    /// With --report: a phantom's truth (OUT.truth.json, as ctmesh phantom writes it), to
    /// add the accuracy of the mesh and of ISO50 against it.
    #[arg(long, value_name = "T.truth.json", requires = "report")]
    pub truth: Option<PathBuf>,
    #[command(flatten)]
    pub tuning: TuningArgs,
    #[command(flatten)]
    pub job: JobArgs,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Materials as `-m` flags or a TOML file (`extract`, `slice`, `info --histogram`).
#[derive(Debug, Args, Clone)]
pub struct MaterialArgs {
    /// A material as NAME=VALUE+-TOL (or NAME=VALUE±TOL) in raw CT values; repeat it, one
    /// per material, numbered 0, 1, 2, … in the order given.
    #[arg(short = 'm', long = "material", value_name = "NAME=VALUE+-TOL")]
    pub materials: Vec<String>,
    /// Materials from a TOML file ([[material]] with name, value, tol); they come before any -m.
    /// For extract, the word auto: the materials ctmesh info suggests for the volume (the -m
    /// flags used are printed, to repeat the run).
    #[arg(long = "materials", value_name = "FILE.toml|auto")]
    pub materials_file: Option<PathBuf>,
}

/// `ctmesh info --histogram`: the histogram as a picture.
#[derive(Debug, Args, Clone)]
pub struct HistogramArgs {
    /// Also draw the value histogram (log counts) with the material ranges as a PNG.
    #[arg(long, value_name = "H.png")]
    pub histogram: Option<PathBuf>,
    /// With --histogram: the ranges to shade (default: the suggested materials).
    #[command(flatten)]
    pub materials: MaterialArgs,
}

/// The method's tuning flags, shared by `extract` and `slice`.
#[derive(Debug, Args, Clone)]
pub struct TuningArgs {
    /// The scanner's PSF width in voxels, if known (otherwise estimated from the edges).
    #[arg(long, value_name = "SIGMA", allow_negative_numbers = true)]
    pub psf: Option<f64>,
    /// Gaussian pre-smoothing of the gradients in voxels; 0 for none (default: chosen from
    /// the scan's noise, up to 0.7 voxel where the noise is 4 % of the smallest contrast).
    #[arg(long, value_name = "SIGMA", allow_negative_numbers = true)]
    pub smooth: Option<f64>,
    /// Hysteresis thresholds.
    #[arg(long, value_enum, default_value = "blur")]
    pub thresholds: ThresholdArg,
    /// Sub-voxel edge position.
    #[arg(long, value_enum, default_value = "gaussian")]
    pub subvoxel: SubvoxelArg,
    /// Edge normals.
    #[arg(long, value_enum, default_value = "gradient")]
    pub normals: NormalsArg,
    /// Data term of the graph-cut.
    #[arg(long, value_enum, default_value = "robust")]
    pub data_term: DataTermArg,
    /// Weight λ of the smoothness term.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub lambda: f64,
    /// Steps of the offset-point descent at most (each d/2).
    #[arg(long, default_value_t = crate::stage::offsets::DEFAULT_MAX_STEPS)]
    pub max_steps: u32,
    /// Components of the labels to keep: those the values support, or all.
    #[arg(long, value_enum, default_value = "values")]
    pub floor: FloorArg,
    /// Move curved surfaces by the bias a Gaussian blur gives them (σ²·H along the
    /// normal, H the mean curvature): for data whose blur is a Gaussian of the given or
    /// estimated width, such as simulations. Off by default: on cone-beam
    /// reconstructions it was measured to move surfaces away from the truth.
    #[arg(long)]
    pub curvature_correction: bool,
}

/// A volume axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum AxisArg {
    X,
    Y,
    Z,
}

#[derive(Debug, Args)]
pub struct SliceArgs {
    #[command(flatten)]
    pub input: InputArgs,
    #[command(flatten)]
    pub materials: MaterialArgs,
    /// The picture to write (.png).
    #[arg(short, long, value_name = "SLICE.png")]
    pub output: PathBuf,
    /// The axis across which to slice.
    #[arg(long, value_enum, default_value = "z")]
    pub axis: AxisArg,
    /// The slice's voxel index along --axis (default: the middle one).
    #[arg(long, value_name = "K")]
    pub index: Option<u64>,
    /// Pixels per voxel (default: enough for a short side of at least 512 pixels).
    #[arg(long, value_name = "N")]
    pub scale: Option<u32>,
    /// Draw this mesh's intersection (a multi-material PLY as extract writes it) instead of
    /// running the extract phases.
    #[arg(long, value_name = "M.ply")]
    pub mesh: Option<PathBuf>,
    /// With --mesh: also draw these edge-points (as extract --edge-points writes them).
    #[arg(long, value_name = "E.ply", requires = "mesh")]
    pub edge_points: Option<PathBuf>,
    /// Without --mesh: run the extract phases on the slab of 2N+1 slices around the slice
    /// (clipped to the volume); the graph-cut then sees only that slab.
    #[arg(long, value_name = "N", default_value_t = 24)]
    pub slab: u64,
    #[command(flatten)]
    pub tuning: TuningArgs,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Where `ctmesh render` looks from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ViewArg {
    /// From (+1, +1, +1), z up.
    Iso,
    /// From +x: y to the right, z up.
    X,
    /// From −y: x to the right, z up.
    Y,
    /// From +z: x to the right, y up.
    Z,
}

#[derive(Debug, Args)]
pub struct RenderArgs {
    /// The mesh: a multi-material PLY as extract writes it.
    pub mesh: PathBuf,
    /// The picture to write (.png).
    #[arg(short, long, value_name = "VIEW.png")]
    pub output: PathBuf,
    /// Picture size in pixels.
    #[arg(long, value_name = "W,H", default_value = "1024,768")]
    pub size: String,
    /// Where to look from.
    #[arg(long, value_enum, default_value = "iso")]
    pub view: ViewArg,
    /// Material names for the legend, in label order (default: material 0, material 1, …).
    #[arg(long, value_name = "NAME,NAME,...")]
    pub names: Option<String>,
    #[command(flatten)]
    pub run: RunArgs,
}

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The mesh: a multi-material PLY as extract writes it.
    pub mesh: PathBuf,
    /// The folder to write report.json, report.html and components.csv into (created if
    /// absent).
    #[arg(short, long, value_name = "DIR")]
    pub output: PathBuf,
    /// The volume the mesh was extracted from: adds its box (the surrounding material's
    /// volume, which components touch the border), the slices and the histogram, and with
    /// the materials the comparison with ISO50.
    #[arg(long, value_name = "V")]
    pub volume: Option<PathBuf>,
    #[command(flatten)]
    pub raw: RawArgs,
    /// The materials the mesh was made with, in label order (names for the tables; with
    /// --volume also the ISO50 baseline, the slices' grey window and the histogram's ranges).
    #[command(flatten)]
    pub materials: MaterialArgs,
    /// With --volume: the edge-points to draw on the slices (as extract --edge-points
    /// writes them).
    #[arg(long, value_name = "E.ply", requires = "volume")]
    pub edge_points: Option<PathBuf>,
    /// A phantom's truth (OUT.truth.json), to add the accuracy against it.
    #[arg(long, value_name = "T.truth.json")]
    pub truth: Option<PathBuf>,
    /// Leave out the comparison with ISO50 (which runs the ISO50 method on the volume).
    #[arg(long)]
    pub no_iso50: bool,
    #[command(flatten)]
    pub run: RunArgs,
}

#[derive(Debug, Args)]
pub struct CompletionsArgs {
    /// The shell to complete for.
    #[arg(value_enum)]
    pub shell: clap_complete::Shell,
}

#[derive(Debug, Args)]
pub struct ManArgs {
    /// The subcommand whose page to print, ctmesh-SUBCOMMAND(1) (default: ctmesh(1), which
    /// lists the subcommands).
    #[arg(value_name = "SUBCOMMAND")]
    pub subcommand: Option<String>,
    /// Write every page instead, ctmesh.1 and ctmesh-SUBCOMMAND.1 for each subcommand, into
    /// this folder (created if absent).
    #[arg(long, value_name = "DIR", conflicts_with = "subcommand")]
    pub dir: Option<PathBuf>,
}
