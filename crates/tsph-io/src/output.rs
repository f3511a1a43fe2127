//! Output files: VTK XML frames and their `.pvd` collection, CSV histories
//! and the run summary. Every file that is replaced is written to a
//! temporary name first and renamed, so a killed run never leaves a
//! truncated frame, collection or summary behind.

use std::io::Write;
use std::path::{Path, PathBuf};
use tsph_core::tsph_kernels::Real;
use tsph_core::tsph_materials::{VOIGT_NAMES, voigt_index, von_mises};
use tsph_core::{Solver, State};
use vtkio::model::*;

/// Writes `bytes` to `path` atomically (temporary file + rename), forced
/// to the disk before the rename so that a power loss cannot leave an
/// empty file under the name.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    replace(path, bytes, true, None)
}

/// [`write_atomic`], keeping the file `path` held before as `previous`.
/// The new text is complete and on the disk before the old one is moved
/// aside, so a kill leaves `path` missing only for the microseconds between
/// the two renames (and then `previous` holds the last complete text).
pub fn write_atomic_keeping(path: &Path, bytes: &[u8], previous: &Path) -> std::io::Result<()> {
    replace(path, bytes, true, Some(previous))
}

/// [`write_atomic_keeping`] of what `write` writes to the file, streamed.
pub fn write_atomic_keeping_with(
    path: &Path,
    previous: &Path,
    write: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> std::io::Result<()> {
    replace_with(path, true, Some(previous), write)
}

/// [`write_atomic`] of what `write` writes to the file, streamed (a
/// frame is encoded into the file an array at a time, never whole in
/// memory).
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> std::io::Result<()> {
    replace_with(path, true, None, write)
}

/// Writes `bytes` to `path` by temporary file and rename, with or without
/// forcing the data to the disk first. Without, the rename still protects
/// against a killed process (the old or the new file, never a cut one);
/// only a power loss can lose the new text.
fn replace(path: &Path, bytes: &[u8], sync: bool, keep: Option<&Path>) -> std::io::Result<()> {
    replace_with(path, sync, keep, |f| f.write_all(bytes))
}

/// [`replace`] with the file's content written by `write`.
fn replace_with(
    path: &Path,
    sync: bool,
    keep: Option<&Path>,
    write: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        write(&mut f)?;
        if sync {
            f.sync_data()?;
        }
        Ok(())
    })();
    if let Err(e) = written {
        // a full disk or a file-size limit: the cut temporary file is not
        // left beside the outputs (best effort; the error is what matters)
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    if let Some(previous) = keep
        && path.is_file()
    {
        std::fs::rename(path, previous)?;
    }
    std::fs::rename(&tmp, path)
}

/// Which stress components are meaningful in dimension `dim`: those its
/// state stores ([`tsph_core::stored_components`]).
pub fn stress_components(dim: usize) -> Vec<usize> {
    use tsph_core::stored_components;
    match dim {
        1 => stored_components::<1>(),
        2 => stored_components::<2>(),
        _ => stored_components::<3>(),
    }
    .to_vec()
}

fn pad3<T: Real>(v: &[T]) -> [f64; 3] {
    let mut a = [0.0; 3];
    for (k, x) in v.iter().enumerate().take(3) {
        a[k] = x.to_f64();
    }
    a
}

/// The cells of a frame: what ParaView's filters see between the points.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameCells<'a> {
    /// One vertex cell per real particle (point sets: there is no mesh).
    Vertices,
    /// The cells of the lattice whose nodes the real particles are, given
    /// by its node counts per axis (x fastest, the order of
    /// `Particles::lattice`): lines in 1D, quadrilaterals in 2D, hexahedra
    /// in 3D, so that Contour, Surface and Plot Over Line work on the
    /// point fields without a Delaunay filter.
    Lattice(&'a [usize]),
}

impl<'a> FrameCells<'a> {
    /// The cells of `scene`'s frames: its lattice's, or vertices for a
    /// point set.
    pub fn of(scene: &'a crate::Scene) -> Self {
        match &scene.geometry {
            crate::scene::Geometry::Lattice(l) => FrameCells::Lattice(&l.real_counts),
            _ => FrameCells::Vertices,
        }
    }
}

/// The connectivity, offsets and types of `cells` over `n` points; vertex
/// cells when the lattice counts do not multiply to `n`.
fn cell_list(cells: FrameCells, n: usize) -> (Vec<u64>, Vec<u64>, Vec<CellType>) {
    let counts = match cells {
        FrameCells::Lattice(c) if !c.is_empty() && c.iter().product::<usize>() == n => c,
        _ => {
            return (
                (0..n as u64).collect(),
                (1..=n as u64).collect(),
                vec![CellType::Vertex; n],
            );
        }
    };
    let nx = counts[0];
    let ny = counts.get(1).copied().unwrap_or(1);
    let node = |i: usize, j: usize, k: usize| (i + nx * (j + ny * k)) as u64;
    let (kind, corners): (CellType, &[[usize; 3]]) = match counts.len() {
        1 => (CellType::Line, &[[0, 0, 0], [1, 0, 0]]),
        2 => (
            CellType::Quad,
            &[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]],
        ),
        _ => (
            CellType::Hexahedron,
            &[
                [0, 0, 0],
                [1, 0, 0],
                [1, 1, 0],
                [0, 1, 0],
                [0, 0, 1],
                [1, 0, 1],
                [1, 1, 1],
                [0, 1, 1],
            ],
        ),
    };
    let cells_along = |d: usize| counts.get(d).map_or(1, |c| c.saturating_sub(1));
    let (cx, cy, cz) = (cells_along(0), cells_along(1), cells_along(2));
    let m = cx * cy * cz;
    let mut connectivity = Vec::with_capacity(m * corners.len());
    let mut offsets = Vec::with_capacity(m);
    for k in 0..cz {
        for j in 0..cy {
            for i in 0..cx {
                for c in corners {
                    connectivity.push(node(i + c[0], j + c[1], k + c[2]));
                }
                offsets.push(connectivity.len() as u64);
            }
        }
    }
    (connectivity, offsets, vec![kind; m])
}

/// Builds the VTK model of the real particles at the solver's current time:
/// points at the *reference* positions (use Warp By Vector on
/// `displacement` for the deformed configuration), the cells `cells`, and
/// the point fields `velocity`, `displacement` (3-vectors), `stress`
/// (3 × 3 tensor), `stress_<ij>` for the meaningful components,
/// `von_mises_stress`, `eq_vp_strain` and `volume`.
pub fn frame_model<T: Real, const D: usize>(
    solver: &Solver<T, D>,
    title: &str,
    cells: FrameCells,
) -> Vtk {
    let n = solver.particles().real.len();
    model_of(solver, title, None, cell_list(cells, n))
}

/// The model of one rank's piece of a frame ([`Piece`]): the fields of
/// [`frame_model`] at the piece's points, with its cells.
pub fn piece_model<T: Real, const D: usize>(
    solver: &Solver<T, D>,
    title: &str,
    piece: &Piece,
) -> Vtk {
    model_of(solver, title, Some(&piece.points), piece.cells.clone())
}

/// The model of the real particles `points` (all of them for `None`) with
/// the cells `cells` (over the points' places in `points`).
fn model_of<T: Real, const D: usize>(
    solver: &Solver<T, D>,
    title: &str,
    points: Option<&[u32]>,
    cells: (Vec<u64>, Vec<u64>, Vec<CellType>),
) -> Vtk {
    let p = solver.particles();
    let st: &State<T, D> = solver.state();
    let ids: Vec<usize> = match points {
        Some(list) => list.iter().map(|&j| j as usize).collect(),
        None => (0..p.real.len()).collect(),
    };
    let each = |f: &dyn Fn(usize) -> f64| -> Vec<f64> { ids.iter().map(|&i| f(i)).collect() };
    let vec3 =
        |f: &dyn Fn(usize) -> [f64; 3]| -> Vec<f64> { ids.iter().flat_map(|&i| f(i)).collect() };
    let positions = vec3(&|i| pad3(p.real.positions[i].as_slice()));
    let velocity = vec3(&|i| pad3(st.velocity[i].as_slice()));
    let displacement = vec3(&|i| pad3(st.displacement[i].as_slice()));
    let mut tensor = Vec::with_capacity(9 * ids.len());
    for &i in &ids {
        let s = st.stress.get(i);
        for a in 0..3 {
            for b in 0..3 {
                tensor.push(s[voigt_index(a, b)].to_f64());
            }
        }
    }
    let mut attrs = vec![
        Attribute::DataArray(DataArray {
            name: "velocity".into(),
            elem: ElementType::Vectors,
            data: velocity.into(),
        }),
        Attribute::DataArray(DataArray {
            name: "displacement".into(),
            elem: ElementType::Vectors,
            data: displacement.into(),
        }),
        Attribute::DataArray(DataArray {
            name: "stress".into(),
            elem: ElementType::Tensors,
            data: tensor.into(),
        }),
    ];
    for k in stress_components(D) {
        let v = each(&|i| st.stress.component(i, k).to_f64());
        attrs.push(scalar_array(&format!("stress_{}", VOIGT_NAMES[k]), v));
    }
    attrs.push(scalar_array(
        "von_mises_stress",
        each(&|i| von_mises(&st.stress.get(i)).to_f64()),
    ));
    // an elastic state carries no ε̄vp: its frames have no such field
    if !st.eq_vp_strain.is_empty() {
        attrs.push(scalar_array(
            "eq_vp_strain",
            each(&|i| st.eq_vp_strain[i].to_f64()),
        ));
    }
    attrs.push(scalar_array(
        "volume",
        each(&|i| p.real.volumes[i].to_f64()),
    ));
    unstructured_grid(title, positions, cells, attrs)
}

/// One rank's piece of a frame written in pieces (`--pieces`): its own
/// real particles and the cells each of whose first corner it owns (a
/// lattice cell is in exactly one piece), with the corners of those cells
/// that other ranks own ([`Piece::extra`], brought before each frame by
/// [`Solver::fetch`]). A point set's piece is its own particles, one
/// vertex cell each.
#[derive(Clone, Debug, PartialEq)]
pub struct Piece {
    /// The real particles of the piece, increasing.
    pub points: Vec<u32>,
    /// The cells (connectivity over the places in `points`, offsets,
    /// types).
    pub cells: (Vec<u64>, Vec<u64>, Vec<CellType>),
    /// The particles of `points` this rank does not own, increasing.
    pub extra: Vec<u32>,
}

impl Piece {
    /// The piece of the rank owning `own` of the `n` real particles, with
    /// the frame's cells `cells`.
    pub fn of(cells: FrameCells, n: usize, own: &tsph_core::Runs) -> Self {
        let (conn, offsets, types) = cell_list(cells, n);
        let mut keep = own.mask(n);
        let owned = keep.clone();
        // the cells whose first corner is this rank's, and their corners
        // (by particle, then by place in the piece)
        let (mut c2, mut o2, mut t2) = (Vec::new(), Vec::new(), Vec::new());
        let mut start = 0usize;
        for (&end, &kind) in offsets.iter().zip(&types) {
            let corners = &conn[start..end as usize];
            start = end as usize;
            if owned[corners[0] as usize] {
                corners.iter().for_each(|&j| keep[j as usize] = true);
                c2.extend_from_slice(corners);
                o2.push(c2.len() as u64);
                t2.push(kind);
            }
        }
        let points: Vec<u32> = (0..n as u32).filter(|&j| keep[j as usize]).collect();
        let extra: Vec<u32> = points
            .iter()
            .copied()
            .filter(|&j| !owned[j as usize])
            .collect();
        let mut place = vec![u64::MAX; n];
        for (k, &j) in points.iter().enumerate() {
            place[j as usize] = k as u64;
        }
        c2.iter_mut().for_each(|j| *j = place[*j as usize]);
        Self {
            points,
            cells: (c2, o2, t2),
            extra,
        }
    }
}

/// The file of rank `rank`'s piece of frame `k`.
pub fn piece_name(k: usize, rank: usize) -> String {
    format!("frame_{k:05}_{rank}.vtu")
}

/// The file of frame `k` written in pieces: the `.pvtu` listing them.
pub fn pvtu_name(k: usize) -> String {
    format!("frame_{k:05}.pvtu")
}

/// A one-component point field named `name`.
pub fn scalar_array(name: &str, values: Vec<f64>) -> Attribute {
    Attribute::DataArray(DataArray {
        name: name.into(),
        elem: ElementType::Scalars {
            num_comp: 1,
            lookup_table: None,
        },
        data: values.into(),
    })
}

/// The model of one inline unstructured-grid piece: `points` (x, y, z per
/// point), the cells as (connectivity, offsets, types) and the point
/// fields, the shape [`crate::vtu::write`] serialises.
pub fn unstructured_grid(
    title: &str,
    points: Vec<f64>,
    (connectivity, offsets, types): (Vec<u64>, Vec<u64>, Vec<CellType>),
    point: Vec<Attribute>,
) -> Vtk {
    Vtk {
        version: Version::new_xml(1, 0),
        title: title.to_string(),
        byte_order: ByteOrder::LittleEndian,
        file_path: None,
        data: DataSet::inline(UnstructuredGridPiece {
            points: points.into(),
            cells: Cells {
                cell_verts: VertexNumbers::XML {
                    connectivity,
                    offsets,
                },
                types,
            },
            data: Attributes {
                point,
                cell: vec![],
            },
        }),
    }
}

/// Serialises a frame model ([`frame_model`]) as a zlib-compressed VTK
/// XML `.vtu` (`crate::vtu`: the writer, and why it is not vtkio's).
pub fn vtu_bytes(vtk: Vtk) -> Result<Vec<u8>, crate::vtu::VtuError> {
    crate::vtu::write(&vtk)
}

/// A `.pvd` collection: the frames written so far with their times.
#[derive(Clone, Debug, Default)]
pub struct Collection {
    entries: Vec<(f64, String)>,
}

impl Collection {
    /// Adds a frame (time in s, file name relative to the collection).
    pub fn push(&mut self, time: f64, file: String) {
        self.entries.push((time, file));
    }
    /// The frames listed: `(time in s, file name)`.
    pub fn entries(&self) -> &[(f64, String)] {
        &self.entries
    }
    /// Number of frames.
    pub fn len(&self) -> usize {
        self.entries.len()
    }
    /// True when no frame was added.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
    /// The XML text. Written by hand: vtkio has no PVD support, and the
    /// format is four fixed lines around one element per frame.
    pub fn xml(&self) -> String {
        let mut s = String::from(PVD_HEAD);
        for (t, f) in &self.entries {
            s.push_str(&pvd_entry(*t, f));
        }
        s.push_str(PVD_TAIL);
        s
    }
}

const PVD_HEAD: &str = "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  <Collection>\n";
const PVD_TAIL: &str = "  </Collection>\n</VTKFile>\n";

fn pvd_entry(t: f64, file: &str) -> String {
    format!("    <DataSet timestep=\"{t:e}\" group=\"\" part=\"0\" file=\"{file}\"/>\n")
}

/// A `.pvd` collection kept on disk while frames are added to it, at a cost
/// per frame that does not grow with the number of frames: the file is
/// written whole (atomically) once, and each frame then overwrites only
/// the closing lines with its element and the closing lines again, in one
/// positioned write. The text on disk is always [`Collection::xml`] of the
/// frames added so far.
///
/// A positioned write of a few hundred bytes is done by the kernel as a
/// whole before a signal (even SIGKILL) ends the process, so a killed run
/// leaves the old or the new collection, never a cut one. A power loss in
/// the middle of a write can cut it; a resumed run rewrites the collection
/// whole from its checkpoint.
#[derive(Debug)]
pub struct CollectionFile {
    file: std::fs::File,
    collection: Collection,
    /// Where the closing lines start.
    tail_at: u64,
}

impl CollectionFile {
    /// Writes `collection` to `path` atomically and keeps it open for
    /// appending.
    pub fn create(path: &Path, collection: Collection) -> std::io::Result<Self> {
        let text = collection.xml();
        write_atomic(path, text.as_bytes())?;
        let file = std::fs::OpenOptions::new().write(true).open(path)?;
        Ok(Self {
            file,
            collection,
            tail_at: (text.len() - PVD_TAIL.len()) as u64,
        })
    }

    /// Adds a frame (time in s, file name relative to the collection).
    pub fn push(&mut self, time: f64, name: String) -> std::io::Result<()> {
        use std::os::unix::fs::FileExt;
        let entry = pvd_entry(time, &name);
        let bytes = format!("{entry}{PVD_TAIL}");
        self.file.write_all_at(bytes.as_bytes(), self.tail_at)?;
        self.tail_at += entry.len() as u64;
        self.collection.push(time, name);
        Ok(())
    }

    /// Forces the collection to the disk.
    pub fn sync(&self) -> std::io::Result<()> {
        self.file.sync_data()
    }

    /// The frames listed.
    pub fn collection(&self) -> &Collection {
        &self.collection
    }
}

/// Formats a row of a CSV history with full precision (Rust's shortest
/// round-trip representation of each `f64`).
pub fn csv_row(t: f64, values: &[f64]) -> String {
    let mut s = format!("{t:e}");
    for v in values {
        s.push(',');
        s.push_str(&format!("{v:e}"));
    }
    s.push('\n');
    s
}

/// The file names that a run writes into its output folder.
pub fn is_run_output(name: &str) -> bool {
    name == "probes.csv"
        || name == "energy.csv"
        || name == "summary.json"
        || name == MANIFEST
        || name == crate::resume::CHECKPOINT
        || name == crate::resume::PREVIOUS
        || crate::resume::part_of(name).is_some()
        || name.ends_with(".pvd")
        || (name.starts_with("frame_") && (name.ends_with(".vtu") || name.ends_with(".pvtu")))
        || name.ends_with(".tmp")
}

/// The path of frame `k`.
pub fn frame_name(k: usize) -> String {
    format!("frame_{k:05}.vtu")
}

/// The file in an output folder that lists every file the run wrote there:
/// `--force` removes only what it names.
pub const MANIFEST: &str = "tsph-manifest.json";

/// The lock file a run holds in its output folder for its life: it holds
/// the process id, so a lock left by a killed run (a dead process) does not
/// block.
pub const LOCK: &str = "tsph.lock";

/// What an output folder's manifest lists: the run's fixed files and the
/// number of frames (`frame_00000.vtu` … in order), so that its size does
/// not grow with the frames.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Manifest {
    /// The files other than the frames.
    pub files: Vec<String>,
    /// Frames `0..frames` (a frame is counted before it is written).
    pub frames: usize,
    /// With frames in pieces (`--pieces`), the most ranks that wrote them:
    /// frame `k` is `frame_k.pvtu` and its pieces `frame_k_r.vtu`, and the
    /// checkpoint's parts `checkpoint_r.json` (and `.previous.json`), for
    /// `r` below this; 0 for whole frames (and then not written, so that the
    /// manifest of a run without pieces is what it was before them).
    pub pieces: usize,
}

/// `dir`'s manifest; `None` when there is none (or it cannot be read).
pub fn read_manifest(dir: &Path) -> Option<Manifest> {
    let text = std::fs::read_to_string(dir.join(MANIFEST)).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let files = v
        .get("files")?
        .as_array()?
        .iter()
        .map(|f| f.as_str().map(str::to_string))
        .collect::<Option<Vec<String>>>()?;
    let frames = usize::try_from(v.get("frames")?.as_u64()?).ok()?;
    let pieces = match v.get("pieces") {
        Some(p) => usize::try_from(p.as_u64()?).ok()?,
        None => 0,
    };
    Some(Manifest {
        files,
        frames,
        pieces,
    })
}

/// Writes `dir`'s manifest by temporary file and rename, not forced to the
/// disk: it is rewritten at every frame, and a manifest lost to a power
/// loss only makes `--force` refuse the folder (what the manifest does not
/// name is never removed).
pub fn write_manifest(dir: &Path, m: &Manifest) -> std::io::Result<()> {
    let mut v = serde_json::json!({ "written_by": "tsph", "files": m.files, "frames": m.frames });
    if m.pieces > 0 {
        v["pieces"] = m.pieces.into();
    }
    let text = serde_json::to_string_pretty(&v).map_err(std::io::Error::other)?;
    replace(&dir.join(MANIFEST), text.as_bytes(), false, None)
}

/// True when `name` is accounted for by `manifest`: listed, one of its
/// frames (or of their pieces), the manifest itself, the lock, or the
/// temporary file of one of those (a write a kill interrupted).
pub fn accounted(name: &str, manifest: &Manifest) -> bool {
    let base = name.strip_suffix(".tmp").unwrap_or(name);
    frame_of(base, manifest.pieces).is_some_and(|k| k < manifest.frames)
        || crate::resume::part_of(base).is_some_and(|r| r < manifest.pieces)
        || base == MANIFEST
        || base == LOCK
        || manifest.files.iter().any(|m| m == base)
}

/// The frame a frame file `name` belongs to: `frame_k.vtu`, or with
/// frames in pieces written by up to `pieces` ranks `frame_k.pvtu` and
/// `frame_k_r.vtu` (`r < pieces`), exactly as this tsph names them.
pub fn frame_of(name: &str, pieces: usize) -> Option<usize> {
    let rest = name.strip_prefix("frame_")?;
    let number = |t: &str| t.parse::<usize>().ok();
    if let Some(t) = rest.strip_suffix(".pvtu") {
        let k = number(t)?;
        return (pieces > 0 && pvtu_name(k) == name).then_some(k);
    }
    let t = rest.strip_suffix(".vtu")?;
    match t.split_once('_') {
        Some((k, r)) => {
            let (k, r) = (number(k)?, number(r)?);
            (r < pieces && piece_name(k, r) == name).then_some(k)
        }
        None => number(t).filter(|&k| frame_name(k) == name),
    }
}

/// The process id holding `dir`'s lock, if the lock exists and that process
/// is alive (Linux: `/proc/<pid>` exists).
pub fn live_lock(dir: &Path) -> Option<u32> {
    let pid: u32 = std::fs::read_to_string(dir.join(LOCK))
        .ok()?
        .trim()
        .parse()
        .ok()?;
    (pid != std::process::id() && Path::new(&format!("/proc/{pid}")).exists()).then_some(pid)
}

/// Lists the earlier run outputs in `dir`.
pub fn existing_outputs(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut v = Vec::new();
    if dir.is_dir() {
        for e in std::fs::read_dir(dir)? {
            let e = e?;
            if let Some(n) = e.file_name().to_str()
                && is_run_output(n)
            {
                v.push(e.path());
            }
        }
    }
    v.sort();
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lattice_gets_its_cells_and_a_point_set_its_vertices() {
        let (c, o, t) = cell_list(FrameCells::Vertices, 3);
        assert_eq!(
            (c, o, t),
            (vec![0, 1, 2], vec![1, 2, 3], vec![CellType::Vertex; 3])
        );
        // counts that do not match the points fall back to vertices
        let (_, _, t) = cell_list(FrameCells::Lattice(&[2, 2]), 5);
        assert_eq!(t, vec![CellType::Vertex; 5]);
        let (c, o, t) = cell_list(FrameCells::Lattice(&[3]), 3);
        assert_eq!(
            (c, o, t),
            (vec![0, 1, 1, 2], vec![2, 4], vec![CellType::Line; 2])
        );
        // 3 × 2 nodes, x fastest: two quadrilaterals, counter-clockwise
        let (c, o, t) = cell_list(FrameCells::Lattice(&[3, 2]), 6);
        assert_eq!(c, vec![0, 1, 4, 3, 1, 2, 5, 4]);
        assert_eq!((o, t), (vec![4, 8], vec![CellType::Quad; 2]));
        // one hexahedron: the bottom face, then the top face above it
        let (c, o, t) = cell_list(FrameCells::Lattice(&[2, 2, 2]), 8);
        assert_eq!(c, vec![0, 1, 3, 2, 4, 5, 7, 6]);
        assert_eq!((o, t), (vec![8], vec![CellType::Hexahedron]));
        let (_, o, _) = cell_list(FrameCells::Lattice(&[4, 3, 5]), 60);
        assert_eq!(o.len(), 3 * 2 * 4);
    }

    /// Pieces of a lattice split in any way hold every cell exactly once,
    /// with the corners it needs, and no point they do not draw.
    #[test]
    fn pieces_cover_every_cell_once() {
        let counts = [5usize, 4, 3];
        let n: usize = counts.iter().product();
        let (conn, offsets, _) = cell_list(FrameCells::Lattice(&counts), n);
        let corners = |c: &[u64], o: &[u64], k: usize| -> Vec<u64> {
            let from = if k == 0 { 0 } else { o[k - 1] as usize };
            c[from..o[k] as usize].to_vec()
        };
        let whole: Vec<Vec<u64>> = (0..offsets.len())
            .map(|k| corners(&conn, &offsets, k))
            .collect();
        // three ranks owning every third particle (the worst cut), and
        // slabs along z
        for owner in [
            (0..n).map(|i| (i % 3) as u32).collect::<Vec<u32>>(),
            (0..n).map(|i| (i / 20) as u32).collect(),
        ] {
            let mut seen = Vec::new();
            for own in tsph_core::Runs::partition(&owner, 3) {
                let p = Piece::of(FrameCells::Lattice(&counts), n, &own);
                let (c, o, t) = &p.cells;
                assert_eq!(t.len(), o.len());
                for k in 0..o.len() {
                    let global: Vec<u64> = corners(c, o, k)
                        .iter()
                        .map(|&l| u64::from(p.points[l as usize]))
                        .collect();
                    assert!(own.contains(global[0] as usize), "a cell of another rank");
                    seen.push(global);
                }
                for &j in &p.points {
                    let drawn = seen.iter().flatten().any(|&x| x == u64::from(j));
                    assert!(own.contains(j as usize) || drawn, "{j} not drawn");
                }
                assert!(p.extra.iter().all(|&j| !own.contains(j as usize)));
            }
            seen.sort();
            let mut all = whole.clone();
            all.sort();
            assert_eq!(seen, all, "every cell once");
        }
        // a point set: each piece its own particles, as vertices
        let own = tsph_core::Runs::partition(&[0, 1, 1, 0, 1], 2).remove(1);
        let p = Piece::of(FrameCells::Vertices, 5, &own);
        assert_eq!(p.points, vec![1, 2, 4]);
        assert_eq!(p.cells.0, vec![0, 1, 2]);
        assert!(p.extra.is_empty());
    }

    #[test]
    fn frame_files_are_told_apart_by_their_names() {
        assert_eq!(frame_of("frame_00012.vtu", 0), Some(12));
        assert_eq!(frame_of("frame_00012.pvtu", 0), None, "no pieces");
        assert_eq!(frame_of("frame_00012.pvtu", 2), Some(12));
        assert_eq!(frame_of("frame_00012_1.vtu", 2), Some(12));
        assert_eq!(frame_of("frame_00012_2.vtu", 2), None, "a third rank");
        assert_eq!(frame_of("frame_12.vtu", 2), None, "not this tsph's name");
        assert_eq!(frame_of("frame_00012_01.vtu", 2), None);
        assert_eq!(frame_of("frames.vtu", 2), None);
        let m = Manifest {
            files: vec!["probes.csv".into()],
            frames: 3,
            pieces: 2,
        };
        assert!(accounted("frame_00002_1.vtu.tmp", &m));
        assert!(!accounted("frame_00003.pvtu", &m));
        assert!(accounted("frame_00000.vtu", &m));
        // the parts of a checkpoint in pieces
        assert!(accounted("checkpoint_1.json", &m));
        assert!(accounted("checkpoint_0.previous.json.tmp", &m));
        assert!(!accounted("checkpoint_2.json", &m), "a third rank");
        assert!(!accounted("checkpoint_01.json", &m));
        assert!(is_run_output("checkpoint_7.previous.json"));
        assert!(!is_run_output("checkpoint_x.json"));
    }

    #[test]
    fn the_collection_on_disk_is_always_the_whole_xml() {
        let dir = std::env::temp_dir().join(format!("tsph-pvd-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("c.pvd");
        let mut start = Collection::default();
        start.push(0.0, frame_name(0));
        let mut file = CollectionFile::create(&path, start).unwrap();
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            file.collection().xml()
        );
        for k in 1..50 {
            file.push(k as f64 * 2.5e-4, frame_name(k)).unwrap();
            assert_eq!(
                std::fs::read_to_string(&path).unwrap(),
                file.collection().xml(),
                "after frame {k}"
            );
        }
        assert_eq!(file.collection().len(), 50);
        // an empty collection is a valid one too
        let empty = CollectionFile::create(&path, Collection::default()).unwrap();
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            empty.collection().xml()
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
