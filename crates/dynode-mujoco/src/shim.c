/* dynode-mujoco's C shim: the only code compiled against MuJoCo's headers.
 *
 * mjModel and mjData are large C structs whose layout changes between MuJoCo versions, so the
 * Rust side never hard-codes it: it asks these functions for the address of each field it
 * uses (once per model / data; MuJoCo allocates every array of an mjData once, in mj_makeData)
 * and for the values of the few enums it needs. Nothing here calls into libmujoco, so the shim
 * adds no link-time dependency: the library itself is loaded at run time (see src/ffi.rs).
 * Field and constant numbers must agree with `ModelField`, `DataField` and `Const` in
 * src/ffi.rs. Unknown numbers return NULL / -1. */
#include <stddef.h>
#include <mujoco/mujoco.h>

_Static_assert(sizeof(mjtNum) == sizeof(double), "dynode-mujoco needs MuJoCo built with double mjtNum");
_Static_assert(sizeof(mjtBool) == 1, "dynode-mujoco reads mjtBool as one byte");

int dynode_mj_header_version(void) { return mjVERSION_HEADER; }

void* dynode_mj_model_field(mjModel* m, int field) {
  switch (field) {
    case 0: return &m->nq;
    case 1: return &m->nv;
    case 2: return &m->nu;
    case 3: return &m->na;
    case 4: return &m->nbody;
    case 5: return &m->njnt;
    case 6: return &m->ngeom;
    case 7: return &m->nsensordata;
    case 8: return &m->opt.timestep;
    case 9: return &m->opt.integrator;
    case 10: return &m->opt.disableflags;
    case 11: return m->jnt_type;
    case 12: return m->jnt_qposadr;
    case 13: return m->jnt_limited;
    case 14: return m->jnt_range;
    case 15: return m->actuator_ctrllimited;
    case 16: return m->actuator_ctrlrange;
    case 17: return m->body_parentid;
    case 18: return m->jnt_dofadr;
    default: return NULL;
  }
}

void* dynode_mj_data_field(mjData* d, int field) {
  switch (field) {
    case 0: return &d->time;
    case 1: return d->qpos;
    case 2: return d->qvel;
    case 3: return d->ctrl;
    case 4: return d->act;
    case 5: return d->xpos;
    case 6: return d->xmat;
    case 7: return d->geom_xpos;
    case 8: return d->subtree_linvel;
    case 9: return d->sensordata;
    case 10: return d->qacc_warmstart;
    default: return NULL;
  }
}

int dynode_mj_const(int which) {
  switch (which) {
    case 0: return mjOBJ_BODY;
    case 1: return mjOBJ_JOINT;
    case 2: return mjOBJ_GEOM;
    case 3: return mjOBJ_ACTUATOR;
    case 4: return mjOBJ_SENSOR;
    case 5: return mjJNT_FREE;
    case 6: return mjJNT_BALL;
    case 7: return mjJNT_SLIDE;
    case 8: return mjJNT_HINGE;
    case 9: return mjINT_RK4;
    case 10: return mjDSBL_ACTUATION;
    default: return -1;
  }
}
