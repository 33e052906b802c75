//! The MuJoCo C API, wrapped in a safe [`Sim`] (one model and its data).
//!
//! - The C library is loaded at run time with `libloading` (found by [`crate::locate`]), so the
//!   crate has no link-time dependency on MuJoCo and builds without it.
//! - Struct fields of `mjModel` / `mjData` are never read at hard-coded offsets: the C shim
//!   (`src/shim.c`, compiled by build.rs against the installed wheel's headers) returns the
//!   address of each field. Without the headers the shim is not compiled and [`library`]
//!   returns [`MujocoError::NoHeaders`].
//! - The library's `mj_version()` must equal the headers' `mjVERSION_HEADER`, else the layout
//!   could differ: [`MujocoError::VersionMismatch`].
//!
//! Every pointer is owned by a [`Sim`], which frees it on drop; slices borrow the `Sim`, and
//! every mutating MuJoCo call takes `&mut Sim`, so the borrow checker rules out aliasing.

// This is the only module of the crate with unsafe code (FFI calls and raw-pointer slices): the
// workspace denies `unsafe_code`, and everything here is exposed through a safe API.
#![allow(unsafe_code)]

use std::ffi::{CStr, CString, c_char, c_int, c_void};
use std::path::{Path, PathBuf};
use std::ptr::NonNull;
use std::sync::OnceLock;

use crate::error::MujocoError;

/// Opaque `mjModel`.
#[repr(C)]
struct MjModel {
    _private: [u8; 0],
}

/// Opaque `mjData`.
#[repr(C)]
struct MjData {
    _private: [u8; 0],
}

#[cfg(dynode_mujoco_shim)]
unsafe extern "C" {
    fn dynode_mj_header_version() -> c_int;
    fn dynode_mj_model_field(m: *mut MjModel, field: c_int) -> *mut c_void;
    fn dynode_mj_data_field(d: *mut MjData, field: c_int) -> *mut c_void;
    fn dynode_mj_const(which: c_int) -> c_int;
}

// Without the shim there is no layout information: `library()` fails before any of these runs.
#[cfg(not(dynode_mujoco_shim))]
unsafe fn dynode_mj_model_field(_m: *mut MjModel, _field: c_int) -> *mut c_void {
    std::ptr::null_mut()
}
#[cfg(not(dynode_mujoco_shim))]
unsafe fn dynode_mj_data_field(_d: *mut MjData, _field: c_int) -> *mut c_void {
    std::ptr::null_mut()
}

/// `mjModel` fields, numbered as in `dynode_mj_model_field` (src/shim.c).
#[derive(Clone, Copy)]
enum ModelField {
    Nq = 0,
    Nv = 1,
    Nu = 2,
    Na = 3,
    Nbody = 4,
    Njnt = 5,
    Ngeom = 6,
    Nsensordata = 7,
    Timestep = 8,
    Integrator = 9,
    Disableflags = 10,
    JntType = 11,
    JntQposadr = 12,
    JntLimited = 13,
    JntRange = 14,
    ActuatorCtrllimited = 15,
    ActuatorCtrlrange = 16,
    BodyParentid = 17,
    JntDofadr = 18,
}

/// `mjData` fields, numbered as in `dynode_mj_data_field` (src/shim.c).
#[derive(Clone, Copy)]
enum DataField {
    Time = 0,
    Qpos = 1,
    Qvel = 2,
    Ctrl = 3,
    Act = 4,
    Xpos = 5,
    Xmat = 6,
    GeomXpos = 7,
    SubtreeLinvel = 8,
    Sensordata = 9,
    QaccWarmstart = 10,
}

/// Enum values, numbered as in `dynode_mj_const` (src/shim.c).
#[derive(Clone, Copy)]
enum Const {
    ObjBody = 0,
    ObjJoint = 1,
    ObjGeom = 2,
    ObjActuator = 3,
    ObjSensor = 4,
    JntFree = 5,
    JntBall = 6,
    JntSlide = 7,
    JntHinge = 8,
    IntRk4 = 9,
    DsblActuation = 10,
}

type ModelDataFn = unsafe extern "C" fn(*const MjModel, *mut MjData);

/// The resolved MuJoCo library.
pub struct Lib {
    _lib: libloading::Library,
    path: PathBuf,
    version: String,
    load_xml:
        unsafe extern "C" fn(*const c_char, *const c_void, *mut c_char, c_int) -> *mut MjModel,
    delete_model: unsafe extern "C" fn(*mut MjModel),
    copy_model: unsafe extern "C" fn(*mut MjModel, *const MjModel) -> *mut MjModel,
    make_data: unsafe extern "C" fn(*const MjModel) -> *mut MjData,
    copy_data: unsafe extern "C" fn(*mut MjData, *const MjModel, *const MjData) -> *mut MjData,
    delete_data: unsafe extern "C" fn(*mut MjData),
    reset_data: ModelDataFn,
    forward: ModelDataFn,
    step: ModelDataFn,
    step1: ModelDataFn,
    step2: ModelDataFn,
    kinematics: ModelDataFn,
    com_pos: ModelDataFn,
    com_vel: ModelDataFn,
    subtree_vel: ModelDataFn,
    name2id: unsafe extern "C" fn(*const MjModel, c_int, *const c_char) -> c_int,
    id2name: unsafe extern "C" fn(*const MjModel, c_int, c_int) -> *const c_char,
    consts: [c_int; 11],
}

impl std::fmt::Debug for Lib {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Lib")
            .field("path", &self.path)
            .field("version", &self.version)
            .finish()
    }
}

impl Lib {
    /// Path of the loaded shared library.
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// MuJoCo's version string, e.g. `"4.0.1"`.
    pub fn version(&self) -> &str {
        &self.version
    }
    fn konst(&self, c: Const) -> c_int {
        self.consts[c as usize]
    }

    fn open(path: &Path) -> Result<Lib, MujocoError> {
        #[cfg(not(dynode_mujoco_shim))]
        {
            let _ = path;
            Err(MujocoError::NoHeaders {
                detail: option_env!("DYNODE_MUJOCO_NO_HEADERS")
                    .unwrap_or("headers not found")
                    .to_string(),
            })
        }
        #[cfg(dynode_mujoco_shim)]
        {
            let load_err = |e: libloading::Error| MujocoError::LibraryLoad {
                path: path.display().to_string(),
                detail: e.to_string(),
            };
            // SAFETY: loading libmujoco runs no initialisation code with preconditions.
            let lib = unsafe { libloading::Library::new(path) }.map_err(load_err)?;
            macro_rules! sym {
                ($name:literal) => {
                    // SAFETY: the symbol is the MuJoCo API function of that name, whose C
                    // signature (mujoco.h) is the type of the field it is stored in.
                    *unsafe { lib.get(concat!($name, "\0").as_bytes()) }.map_err(load_err)?
                };
            }
            // MuJoCo's default warning handler prints to stdout, which carries our commands'
            // results (e.g. `settotalmass` deprecation at every cheetah load): route warnings to
            // stderr instead. `mju_user_warning` is a global function pointer of the library.
            let warning_hook: libloading::Symbol<*mut Option<unsafe extern "C" fn(*const c_char)>> =
                // SAFETY: the symbol is MuJoCo's `void (*mju_user_warning)(const char*)`.
                unsafe { lib.get(b"mju_user_warning\0") }.map_err(load_err)?;
            // SAFETY: a valid, aligned pointer into the library's data; set before any other
            // MuJoCo call of this process (the library is loaded once, under a OnceLock).
            unsafe { **warning_hook = Some(warning_to_stderr) };
            let version: unsafe extern "C" fn() -> c_int = sym!("mj_version");
            let version_string: unsafe extern "C" fn() -> *const c_char = sym!("mj_versionString");
            // SAFETY: plain getters without preconditions.
            let (lib_version, headers) = unsafe { (version(), dynode_mj_header_version()) };
            // SAFETY: mj_versionString returns a static NUL-terminated string.
            let version_str = unsafe { CStr::from_ptr(version_string()) }
                .to_string_lossy()
                .into_owned();
            if lib_version != headers {
                return Err(MujocoError::VersionMismatch {
                    library: format!("{version_str} ({lib_version}) at {}", path.display()),
                    headers: format!(
                        "{headers} in {}",
                        option_env!("DYNODE_MUJOCO_INCLUDE").unwrap_or("?")
                    ),
                });
            }
            let mut consts = [0; 11];
            for (i, c) in consts.iter_mut().enumerate() {
                // SAFETY: a pure switch over compile-time constants.
                *c = unsafe { dynode_mj_const(i as c_int) };
            }
            Ok(Lib {
                load_xml: sym!("mj_loadXML"),
                delete_model: sym!("mj_deleteModel"),
                copy_model: sym!("mj_copyModel"),
                make_data: sym!("mj_makeData"),
                copy_data: sym!("mj_copyData"),
                delete_data: sym!("mj_deleteData"),
                reset_data: sym!("mj_resetData"),
                forward: sym!("mj_forward"),
                step: sym!("mj_step"),
                step1: sym!("mj_step1"),
                step2: sym!("mj_step2"),
                kinematics: sym!("mj_kinematics"),
                com_pos: sym!("mj_comPos"),
                com_vel: sym!("mj_comVel"),
                subtree_vel: sym!("mj_subtreeVel"),
                name2id: sym!("mj_name2id"),
                id2name: sym!("mj_id2name"),
                consts,
                path: path.to_path_buf(),
                version: version_str,
                _lib: lib,
            })
        }
    }
}

/// MuJoCo's warnings, on stderr, each distinct message once per process (see `Lib::open`;
/// a sweep loads cheetah's XML once per run). Write failures are ignored: a warning must not
/// become a panic.
#[cfg(dynode_mujoco_shim)]
unsafe extern "C" fn warning_to_stderr(msg: *const c_char) {
    use std::io::Write as _;
    static SEEN: std::sync::Mutex<std::collections::BTreeSet<String>> =
        std::sync::Mutex::new(std::collections::BTreeSet::new());
    if msg.is_null() {
        return;
    }
    // SAFETY: MuJoCo passes a NUL-terminated message.
    let msg = unsafe { CStr::from_ptr(msg) }
        .to_string_lossy()
        .into_owned();
    let first = SEEN
        .lock()
        .map_or(true, |mut seen| seen.insert(msg.clone()));
    if first {
        let _ = writeln!(std::io::stderr().lock(), "MuJoCo warning: {msg}");
    }
}

static LIB: OnceLock<Result<Lib, MujocoError>> = OnceLock::new();

/// The MuJoCo library, loaded on first use (see [`crate::locate`] for where it is looked for).
pub fn library() -> Result<&'static Lib, MujocoError> {
    LIB.get_or_init(|| {
        if !cfg!(dynode_mujoco_shim) {
            return Err(MujocoError::NoHeaders {
                detail: option_env!("DYNODE_MUJOCO_NO_HEADERS")
                    .unwrap_or("headers not found")
                    .to_string(),
            });
        }
        Lib::open(&crate::locate::library_path()?)
    })
    .as_ref()
    .map_err(Clone::clone)
}

/// Kind of a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// 7 qpos (position, quaternion), 6 dofs.
    Free,
    /// 4 qpos (quaternion), 3 dofs.
    Ball,
    /// 1 qpos, 1 dof, translation.
    Slide,
    /// 1 qpos, 1 dof, rotation.
    Hinge,
}

/// What the model says about one joint.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// Its name (empty when unnamed).
    pub name: String,
    /// Its kind.
    pub kind: JointKind,
    /// Whether it has limits.
    pub limited: bool,
    /// The limits (`jnt_range`).
    pub range: [f64; 2],
    /// Index of its first qpos.
    pub qpos_adr: usize,
    /// Index of its first dof.
    pub dof_adr: usize,
}

/// What the model says about one actuator.
#[derive(Debug, Clone, PartialEq)]
pub struct Actuator {
    /// Its name (empty when unnamed).
    pub name: String,
    /// The control range when control is limited.
    pub ctrlrange: Option<[f64; 2]>,
}

/// Kinds of named objects.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Object {
    /// `mjOBJ_BODY`.
    Body,
    /// `mjOBJ_JOINT`.
    Joint,
    /// `mjOBJ_GEOM`.
    Geom,
    /// `mjOBJ_ACTUATOR`.
    Actuator,
    /// `mjOBJ_SENSOR`.
    Sensor,
}

impl Object {
    fn code(self, lib: &Lib) -> c_int {
        lib.konst(match self {
            Object::Body => Const::ObjBody,
            Object::Joint => Const::ObjJoint,
            Object::Geom => Const::ObjGeom,
            Object::Actuator => Const::ObjActuator,
            Object::Sensor => Const::ObjSensor,
        })
    }
}

/// Array sizes of a model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sizes {
    /// Number of generalised positions.
    pub nq: usize,
    /// Number of dofs.
    pub nv: usize,
    /// Number of actuators (controls).
    pub nu: usize,
    /// Number of actuator activations.
    pub na: usize,
    /// Number of bodies (the world included).
    pub nbody: usize,
    /// Number of joints.
    pub njnt: usize,
    /// Number of geoms.
    pub ngeom: usize,
    /// Length of `sensordata`.
    pub nsensordata: usize,
}

/// Cached field addresses of the model (constant for its lifetime).
struct ModelPtrs {
    timestep: *mut f64,
    integrator: *mut c_int,
    disableflags: *mut c_int,
    jnt_type: *const c_int,
    jnt_qposadr: *const c_int,
    jnt_dofadr: *const c_int,
    jnt_limited: *const u8,
    jnt_range: *const f64,
    ctrllimited: *const u8,
    ctrlrange: *const f64,
    body_parentid: *const c_int,
}

/// Cached field addresses of the data (MuJoCo allocates them once, in `mj_makeData`).
struct DataPtrs {
    time: *mut f64,
    qpos: *mut f64,
    qvel: *mut f64,
    ctrl: *mut f64,
    act: *mut f64,
    xpos: *mut f64,
    xmat: *mut f64,
    geom_xpos: *mut f64,
    subtree_linvel: *mut f64,
    sensordata: *mut f64,
    qacc_warmstart: *mut f64,
}

/// A MuJoCo model and one data for it: the unit everything in this crate simulates.
pub struct Sim {
    lib: &'static Lib,
    m: NonNull<MjModel>,
    d: NonNull<MjData>,
    sizes: Sizes,
    mp: ModelPtrs,
    dp: DataPtrs,
}

// SAFETY: a Sim exclusively owns its mjModel and mjData (nothing else points to them), and
// MuJoCo keeps no thread-local state for them, so moving a Sim to another thread is sound. It is
// not Sync: `&Sim` only reads, but no more is needed.
unsafe impl Send for Sim {}

fn slice<'a>(p: *const f64, n: usize) -> &'a [f64] {
    if n == 0 || p.is_null() {
        &[]
    } else {
        // SAFETY: `p` is a MuJoCo array of `n` doubles that lives as long as the owning Sim, and
        // callers tie 'a to a borrow of that Sim.
        unsafe { std::slice::from_raw_parts(p, n) }
    }
}

fn slice_mut<'a>(p: *mut f64, n: usize) -> &'a mut [f64] {
    if n == 0 || p.is_null() {
        &mut []
    } else {
        // SAFETY: as in `slice`, and callers tie 'a to a mutable borrow of the Sim.
        unsafe { std::slice::from_raw_parts_mut(p, n) }
    }
}

impl Sim {
    /// Loads a model from an MJCF (or URDF) file and makes its data (`mj_loadXML`,
    /// `mj_makeData`). Included files are resolved relative to the file's directory.
    pub fn load_xml(path: &Path) -> Result<Sim, MujocoError> {
        let lib = library()?;
        let load_err = |message: String| MujocoError::Load {
            path: path.display().to_string(),
            message,
        };
        if !path.is_file() {
            return Err(load_err("no such file".into()));
        }
        let cpath = CString::new(path.as_os_str().as_encoded_bytes())
            .map_err(|_| load_err("path contains a NUL byte".into()))?;
        let mut err = vec![0 as c_char; 1000];
        // SAFETY: valid NUL-terminated path, no VFS, an error buffer of the size passed.
        let m = unsafe {
            (lib.load_xml)(
                cpath.as_ptr(),
                std::ptr::null(),
                err.as_mut_ptr(),
                err.len() as c_int,
            )
        };
        let Some(m) = NonNull::new(m) else {
            // SAFETY: MuJoCo wrote a NUL-terminated message into the zeroed buffer.
            let msg = unsafe { CStr::from_ptr(err.as_ptr()) }.to_string_lossy();
            return Err(load_err(msg.into_owned()));
        };
        Self::from_model(lib, m)
    }

    fn from_model(lib: &'static Lib, m: NonNull<MjModel>) -> Result<Sim, MujocoError> {
        // SAFETY: `m` is a valid model.
        let d = unsafe { (lib.make_data)(m.as_ptr()) };
        let Some(d) = NonNull::new(d) else {
            // SAFETY: we own `m`.
            unsafe { (lib.delete_model)(m.as_ptr()) };
            return Err(MujocoError::Model("mj_makeData failed".into()));
        };
        let mf = |f: ModelField| {
            // SAFETY: the shim returns the address of a field of the valid model `m`.
            unsafe { dynode_mj_model_field(m.as_ptr(), f as c_int) }
        };
        let int = |f: ModelField| {
            // SAFETY: the size fields are ints (mjmodel.h) at the address the shim returns.
            unsafe { *(mf(f) as *const c_int) }.max(0) as usize
        };
        let sizes = Sizes {
            nq: int(ModelField::Nq),
            nv: int(ModelField::Nv),
            nu: int(ModelField::Nu),
            na: int(ModelField::Na),
            nbody: int(ModelField::Nbody),
            njnt: int(ModelField::Njnt),
            ngeom: int(ModelField::Ngeom),
            nsensordata: int(ModelField::Nsensordata),
        };
        let mp = ModelPtrs {
            timestep: mf(ModelField::Timestep) as *mut f64,
            integrator: mf(ModelField::Integrator) as *mut c_int,
            disableflags: mf(ModelField::Disableflags) as *mut c_int,
            jnt_type: mf(ModelField::JntType) as *const c_int,
            jnt_qposadr: mf(ModelField::JntQposadr) as *const c_int,
            jnt_dofadr: mf(ModelField::JntDofadr) as *const c_int,
            jnt_limited: mf(ModelField::JntLimited) as *const u8,
            jnt_range: mf(ModelField::JntRange) as *const f64,
            ctrllimited: mf(ModelField::ActuatorCtrllimited) as *const u8,
            ctrlrange: mf(ModelField::ActuatorCtrlrange) as *const f64,
            body_parentid: mf(ModelField::BodyParentid) as *const c_int,
        };
        let dp = Self::data_ptrs(d);
        Ok(Sim {
            lib,
            m,
            d,
            sizes,
            mp,
            dp,
        })
    }

    fn data_ptrs(d: NonNull<MjData>) -> DataPtrs {
        let df = |f: DataField| {
            // SAFETY: the shim returns the address of a field of the valid data `d`.
            unsafe { dynode_mj_data_field(d.as_ptr(), f as c_int) as *mut f64 }
        };
        DataPtrs {
            time: df(DataField::Time),
            qpos: df(DataField::Qpos),
            qvel: df(DataField::Qvel),
            ctrl: df(DataField::Ctrl),
            act: df(DataField::Act),
            xpos: df(DataField::Xpos),
            xmat: df(DataField::Xmat),
            geom_xpos: df(DataField::GeomXpos),
            subtree_linvel: df(DataField::SubtreeLinvel),
            sensordata: df(DataField::Sensordata),
            qacc_warmstart: df(DataField::QaccWarmstart),
        }
    }

    /// The library this simulation runs on.
    pub fn lib(&self) -> &'static Lib {
        self.lib
    }
    /// The model's array sizes.
    pub fn sizes(&self) -> Sizes {
        self.sizes
    }
    /// The physics timestep (`opt.timestep`).
    pub fn timestep(&self) -> f64 {
        // SAFETY: address of `m->opt.timestep`, valid while self lives.
        unsafe { *self.mp.timestep }
    }
    /// Whether the model integrates with RK4 (`opt.integrator == mjINT_RK4`).
    pub fn is_rk4(&self) -> bool {
        // SAFETY: address of `m->opt.integrator`.
        unsafe { *self.mp.integrator == self.lib.konst(Const::IntRk4) }
    }

    fn int_at(p: *const c_int, i: usize) -> i64 {
        // SAFETY: callers pass a model int array and an index below its length.
        unsafe { *p.add(i) as i64 }
    }

    /// Joint `i` (panics when `i >= njnt`).
    pub fn joint(&self, i: usize) -> Joint {
        assert!(i < self.sizes.njnt, "joint {i} of {}", self.sizes.njnt);
        let t = Self::int_at(self.mp.jnt_type, i) as c_int;
        let kind = if t == self.lib.konst(Const::JntFree) {
            JointKind::Free
        } else if t == self.lib.konst(Const::JntBall) {
            JointKind::Ball
        } else if t == self.lib.konst(Const::JntSlide) {
            JointKind::Slide
        } else {
            debug_assert_eq!(t, self.lib.konst(Const::JntHinge));
            JointKind::Hinge
        };
        let range = slice(self.mp.jnt_range, 2 * self.sizes.njnt);
        // SAFETY: jnt_limited has njnt entries and i < njnt.
        let limited = unsafe { *self.mp.jnt_limited.add(i) } != 0;
        Joint {
            name: self.name(Object::Joint, i).unwrap_or_default(),
            kind,
            limited,
            range: [range[2 * i], range[2 * i + 1]],
            qpos_adr: Self::int_at(self.mp.jnt_qposadr, i) as usize,
            dof_adr: Self::int_at(self.mp.jnt_dofadr, i) as usize,
        }
    }

    /// Actuator `i` (panics when `i >= nu`).
    pub fn actuator(&self, i: usize) -> Actuator {
        assert!(i < self.sizes.nu, "actuator {i} of {}", self.sizes.nu);
        let range = slice(self.mp.ctrlrange, 2 * self.sizes.nu);
        // SAFETY: actuator_ctrllimited has nu entries and i < nu.
        let limited = unsafe { *self.mp.ctrllimited.add(i) } != 0;
        Actuator {
            name: self.name(Object::Actuator, i).unwrap_or_default(),
            ctrlrange: limited.then(|| [range[2 * i], range[2 * i + 1]]),
        }
    }

    /// Parent body of body `i` (panics when `i >= nbody`).
    pub fn body_parent(&self, i: usize) -> usize {
        assert!(i < self.sizes.nbody);
        Self::int_at(self.mp.body_parentid, i) as usize
    }

    /// The id of a named object (`mj_name2id`).
    pub fn id(&self, kind: Object, name: &str) -> Option<usize> {
        let c = CString::new(name).ok()?;
        // SAFETY: valid model and NUL-terminated name.
        let id = unsafe { (self.lib.name2id)(self.m.as_ptr(), kind.code(self.lib), c.as_ptr()) };
        (id >= 0).then_some(id as usize)
    }

    /// The name of an object (`mj_id2name`), `None` when unnamed or out of range.
    pub fn name(&self, kind: Object, id: usize) -> Option<String> {
        let id = c_int::try_from(id).ok()?;
        // SAFETY: valid model; MuJoCo checks the id and returns NULL when out of range.
        let p = unsafe { (self.lib.id2name)(self.m.as_ptr(), kind.code(self.lib), id) };
        if p.is_null() {
            return None;
        }
        // SAFETY: a NUL-terminated name inside the model.
        Some(unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned())
    }

    fn call(&mut self, f: ModelDataFn) {
        // SAFETY: the model and its own data, both valid; `&mut self` excludes any live slice.
        unsafe { f(self.m.as_ptr(), self.d.as_ptr()) }
    }

    /// `mj_resetData`: qpos = qpos0, zero velocities, controls, time, warm start.
    pub fn reset(&mut self) {
        self.call(self.lib.reset_data)
    }
    /// `mj_forward`.
    pub fn forward(&mut self) {
        self.call(self.lib.forward)
    }
    /// `mj_forward` with actuation disabled, as dm_control's `Physics.after_reset` and
    /// `reset` do.
    pub fn forward_without_actuation(&mut self) {
        let flag = self.lib.konst(Const::DsblActuation);
        // SAFETY: address of `m->opt.disableflags`; the model is exclusively ours.
        let old = unsafe { *self.mp.disableflags };
        unsafe { *self.mp.disableflags = old | flag };
        self.forward();
        // SAFETY: as above.
        unsafe { *self.mp.disableflags = old };
    }
    /// `mj_step`.
    pub fn step(&mut self) {
        self.call(self.lib.step)
    }
    /// `mj_step1` (position- and velocity-dependent computations).
    pub fn step1(&mut self) {
        self.call(self.lib.step1)
    }
    /// `mj_step2` (the rest of a step, given `mj_step1` was called for the current state).
    pub fn step2(&mut self) {
        self.call(self.lib.step2)
    }
    /// dm_control's `Physics.step(n)` (legacy stepping, its default): with Euler-type
    /// integrators `mj_step2`, then `n - 1` times `mj_step`; with RK4 `n` times `mj_step`; then
    /// `mj_step1`, so position- and velocity-dependent quantities (body poses, sensors) are
    /// those of the new state.
    pub fn step_dm_control(&mut self, n: usize) {
        if self.is_rk4() {
            for _ in 0..n {
                self.step();
            }
        } else if n > 0 {
            self.step2();
            for _ in 1..n {
                self.step();
            }
        }
        self.step1();
    }
    /// Body poses, centres of mass and subtree COM velocities of the current qpos / qvel
    /// (`mj_kinematics`, `mj_comPos`, `mj_comVel`, `mj_subtreeVel`), without collisions or
    /// dynamics.
    pub fn kinematics_and_velocities(&mut self) {
        self.call(self.lib.kinematics);
        self.call(self.lib.com_pos);
        self.call(self.lib.com_vel);
        self.call(self.lib.subtree_vel);
    }

    /// Simulation time.
    pub fn time(&self) -> f64 {
        // SAFETY: address of `d->time`.
        unsafe { *self.dp.time }
    }
    /// Sets the simulation time.
    pub fn set_time(&mut self, t: f64) {
        // SAFETY: address of `d->time`.
        unsafe { *self.dp.time = t }
    }
    /// Generalised positions (nq).
    pub fn qpos(&self) -> &[f64] {
        slice(self.dp.qpos, self.sizes.nq)
    }
    /// Generalised positions, writable.
    pub fn qpos_mut(&mut self) -> &mut [f64] {
        slice_mut(self.dp.qpos, self.sizes.nq)
    }
    /// Generalised velocities (nv).
    pub fn qvel(&self) -> &[f64] {
        slice(self.dp.qvel, self.sizes.nv)
    }
    /// Generalised velocities, writable.
    pub fn qvel_mut(&mut self) -> &mut [f64] {
        slice_mut(self.dp.qvel, self.sizes.nv)
    }
    /// Controls (nu).
    pub fn ctrl(&self) -> &[f64] {
        slice(self.dp.ctrl, self.sizes.nu)
    }
    /// Controls, writable.
    pub fn ctrl_mut(&mut self) -> &mut [f64] {
        slice_mut(self.dp.ctrl, self.sizes.nu)
    }
    /// Actuator activations (na).
    pub fn act(&self) -> &[f64] {
        slice(self.dp.act, self.sizes.na)
    }
    /// Body frame positions (nbody x 3).
    pub fn xpos(&self) -> &[f64] {
        slice(self.dp.xpos, 3 * self.sizes.nbody)
    }
    /// Body frame orientations, row-major 3x3 (nbody x 9).
    pub fn xmat(&self) -> &[f64] {
        slice(self.dp.xmat, 9 * self.sizes.nbody)
    }
    /// Geom positions (ngeom x 3).
    pub fn geom_xpos(&self) -> &[f64] {
        slice(self.dp.geom_xpos, 3 * self.sizes.ngeom)
    }
    /// Linear velocity of each body's subtree COM (nbody x 3).
    pub fn subtree_linvel(&self) -> &[f64] {
        slice(self.dp.subtree_linvel, 3 * self.sizes.nbody)
    }
    /// Sensor readings (nsensordata).
    pub fn sensordata(&self) -> &[f64] {
        slice(self.dp.sensordata, self.sizes.nsensordata)
    }
    /// The accelerations the constraint solver starts from next step (nv).
    pub fn qacc_warmstart(&self) -> &[f64] {
        slice(self.dp.qacc_warmstart, self.sizes.nv)
    }
    /// Mutable warm start (nv), e.g. to restore a checkpoint's.
    pub fn qacc_warmstart_mut(&mut self) -> &mut [f64] {
        slice_mut(self.dp.qacc_warmstart, self.sizes.nv)
    }
}

impl Clone for Sim {
    /// A deep copy (`mj_copyModel`, `mj_makeData`, `mj_copyData`): continues bit-identically.
    fn clone(&self) -> Sim {
        // SAFETY: valid source model; NULL dest asks MuJoCo to allocate.
        let m = unsafe { (self.lib.copy_model)(std::ptr::null_mut(), self.m.as_ptr()) };
        let m = NonNull::new(m).expect("mj_copyModel failed (out of memory)");
        let mut sim = Sim::from_model(self.lib, m).expect("mj_makeData failed (out of memory)");
        // SAFETY: dest was made for a copy of this model, so its sizes are those of self.d.
        unsafe { (self.lib.copy_data)(sim.d.as_ptr(), sim.m.as_ptr(), self.d.as_ptr()) };
        sim.dp = Sim::data_ptrs(sim.d);
        sim
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        // SAFETY: both were allocated by MuJoCo, are owned by self and freed once.
        unsafe {
            (self.lib.delete_data)(self.d.as_ptr());
            (self.lib.delete_model)(self.m.as_ptr());
        }
    }
}

impl std::fmt::Debug for Sim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sim")
            .field("sizes", &self.sizes)
            .field("timestep", &self.timestep())
            .field("time", &self.time())
            .finish()
    }
}
