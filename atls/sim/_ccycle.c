/*
 * atls._ccycle: the arithmetic of one control sample in C, for the lean control cycle (atls/cycle.py).
 *
 * Operation for operation what the reference cycle computes with numpy and
 * Python floats, so that every logged value has the same bits (the file is
 * compiled with -ffp-contract=off: a fused multiply-add would round once
 * where the reference rounds twice):
 *   measure()       atls.noise.Sensor.measure: q = qpos + noise, qdot = qvel + noise,
 *                   a dropout (NaN/inf) replaced by the last finite measurement;
 *   pre(xdot)       the RNEA inputs of eqs. (10)-(11): v = Gamma' xdot, a = Gamma'' xdot^2;
 *   bounds(...)     atls.bounds.KBE.evaluate after Pinocchio: b1 (10), b2 (11) with the
 *                   feedback terms, then (12)-(13) and (14)-(15);
 *   reference(...)  atls.paths.joint_reference: (3), (4) into v and a;
 *   finish(ps)      the controller on the KBE's terms: (4), tau = b1 xddot + b2 (9);
 *   finish_command(ps, rnea)  the controller (8) on Pinocchio's inverse dynamics;
 *                   both then the saturation (6) (atls.control.ComputedTorque.saturated),
 *                   data.ctrl through the actuator map, and one row of the log table.
 * Pinocchio, the path, the time-law and the scaler stay in Python.
 *
 * Every array is registered once, at construction, through the buffer protocol
 * (float64 or bool, C-contiguous, sizes checked) and held until the kernel is
 * freed; the per-sample calls take floats, the PathSample and the two arrays
 * Pinocchio returns.  The log row's layout is not assumed: the constructor is
 * given the column of each scalar signal and the first column of each vector.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#define CYCLE_VERSION 2 /* atls.cycle checks it: a stale build is not used */

/* registered arrays */
enum { A_TABLE, A_QPOS, A_QVEL, A_CTRL, A_G, A_V, A_A, A_Q, A_QDOT, A_B1, A_B2, A_NQ, A_NQD, A_DROP, NARR };
static const char *arr_names[NARR] = {"table", "qpos", "qvel", "ctrl", "g", "v", "a", "q", "qdot", "b1", "b2",
                                      "noise_q", "noise_qdot", "dropped"};

/* columns of the log row: the scalar signals, then the first column of each vector */
enum { C_T, C_R, C_RDOT, C_X, C_XDOT, C_XDDOT, C_UMIN, C_UMAX, C_VMIN, C_VMAX, C_INF, NSCAL };
enum { V_Q = NSCAL, V_QDOT, V_QM, V_QDM, V_QD, V_QDD, V_QDDD, V_TC, V_TAU, NCOL };

/* per-joint constants: the controller's, the KBE's, and the state kept between samples */
enum { P_KP, P_KV, P_FRIC, P_TMIN, P_TMAX, /* controller (8), (6) */
       K_KP, K_KV, K_FRIC, K_TMIN, K_TMAX, K_QDMIN, K_QDMAX, /* KBE (11)-(15) */
       S_LASTQ, S_LASTQD, S_TAU, NVEC };

typedef struct {
    PyObject_HEAD
    Py_buffer arr[NARR];
    int have[NARR];
    PyTypeObject *bounds_type;
    Py_ssize_t n, nu, n_samples, width, k;
    Py_ssize_t col[NCOL];
    double t0, T, t;
    double *vec;        /* NVEC * n */
    Py_ssize_t *joint;  /* actuator map: ctrl[a] = tau[joint[a]] / gear[a] */
    double *gear;
    int identity, saturate, have_kbe, initialised;
    long long dropouts, held;
} Kernel;

#define D(s, i) ((double *)(s)->arr[i].buf)
#define VEC(s, i) ((s)->vec + (size_t)(i) * (size_t)(s)->n)

static void Kernel_dealloc(Kernel *s)
{
    int i;
    for (i = 0; i < NARR; i++)
        if (s->have[i])
            PyBuffer_Release(&s->arr[i]);
    Py_XDECREF(s->bounds_type);
    PyMem_Free(s->vec);
    PyMem_Free(s->joint);
    PyMem_Free(s->gear);
    Py_TYPE(s)->tp_free((PyObject *)s);
}

static int is_float64(const Py_buffer *b)
{
    const char *f = b->format;
    if (f != NULL && (f[0] == '@' || f[0] == '='))
        f++;
    return b->itemsize == 8 && f != NULL && strcmp(f, "d") == 0;
}

/* a C-contiguous float64 (bool: itemsize 1) buffer of at least `count` items */
static int get_array(Py_buffer *b, PyObject *obj, Py_ssize_t count, int writable, int boolean, const char *name)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, b, flags) < 0)
        return -1;
    if (boolean ? (b->itemsize != 1 || b->format == NULL || strcmp(b->format, "?") != 0) : !is_float64(b)) {
        PyBuffer_Release(b);
        PyErr_Format(PyExc_TypeError, "%s must be a C-contiguous %s array", name, boolean ? "bool" : "float64");
        return -1;
    }
    if (b->len < count * b->itemsize) {
        PyBuffer_Release(b);
        PyErr_Format(PyExc_ValueError, "%s must hold at least %zd values", name, count);
        return -1;
    }
    if ((uintptr_t)b->buf % (boolean ? 1 : _Alignof(double)) != 0) {
        PyBuffer_Release(b);
        PyErr_Format(PyExc_ValueError, "%s must be aligned", name);
        return -1;
    }
    return 0;
}

/* copy `count` float64 from a buffer-exporting object into `out` */
static int copy_in(PyObject *obj, double *out, Py_ssize_t count, const char *name)
{
    Py_buffer b;
    if (get_array(&b, obj, count, 0, 0, name) < 0)
        return -1;
    if (b.len != count * 8) {
        PyBuffer_Release(&b);
        PyErr_Format(PyExc_ValueError, "%s must hold exactly %zd values", name, count);
        return -1;
    }
    memcpy(out, b.buf, (size_t)count * sizeof(double));
    PyBuffer_Release(&b);
    return 0;
}

static int set_actuators(Kernel *s, PyObject *joint, PyObject *gear)
{
    Py_ssize_t a;
    PyObject *fj = PySequence_Fast(joint, "act_joint must be a sequence"), *fg;
    if (fj == NULL)
        return -1;
    fg = PySequence_Fast(gear, "act_gear must be a sequence");
    if (fg == NULL) {
        Py_DECREF(fj);
        return -1;
    }
    s->nu = PySequence_Fast_GET_SIZE(fj);
    if (PySequence_Fast_GET_SIZE(fg) != s->nu || s->arr[A_CTRL].len < s->nu * 8) {
        PyErr_SetString(PyExc_ValueError, "act_joint, act_gear and ctrl must have one entry per actuator");
        goto fail;
    }
    s->joint = PyMem_Calloc((size_t)(s->nu > 0 ? s->nu : 1), sizeof(Py_ssize_t));
    s->gear = PyMem_Calloc((size_t)(s->nu > 0 ? s->nu : 1), sizeof(double));
    if (s->joint == NULL || s->gear == NULL) {
        PyErr_NoMemory();
        goto fail;
    }
    s->identity = (s->nu == s->n);
    for (a = 0; a < s->nu; a++) {
        s->joint[a] = PyLong_AsSsize_t(PySequence_Fast_GET_ITEM(fj, a));
        s->gear[a] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fg, a));
        if (PyErr_Occurred())
            goto fail;
        if (s->joint[a] < 0 || s->joint[a] >= s->n) {
            PyErr_SetString(PyExc_ValueError, "an actuator's joint is out of range");
            goto fail;
        }
        if (s->joint[a] != a || s->gear[a] != 1.0)
            s->identity = 0;
    }
    Py_DECREF(fj);
    Py_DECREF(fg);
    return 0;
fail:
    Py_DECREF(fj);
    Py_DECREF(fg);
    return -1;
}

static int set_columns(Kernel *s, PyObject *columns)
{
    Py_ssize_t i;
    PyObject *f = PySequence_Fast(columns, "columns must be a sequence");
    if (f == NULL)
        return -1;
    if (PySequence_Fast_GET_SIZE(f) != NCOL) {
        Py_DECREF(f);
        PyErr_Format(PyExc_ValueError, "columns must hold %d entries", NCOL);
        return -1;
    }
    for (i = 0; i < NCOL; i++) {
        Py_ssize_t c = PyLong_AsSsize_t(PySequence_Fast_GET_ITEM(f, i));
        Py_ssize_t span = i < NSCAL ? 1 : s->n;
        if (c == -1 && PyErr_Occurred()) {
            Py_DECREF(f);
            return -1;
        }
        if (c < 0 || c + span > s->width) {
            Py_DECREF(f);
            PyErr_SetString(PyExc_ValueError, "a column lies outside the table's row");
            return -1;
        }
        s->col[i] = c;
    }
    Py_DECREF(f);
    return 0;
}

/* Kernel(*, n, n_samples, width, t0, T, table, qpos, qvel, ctrl, g, v, a, q, qdot, b1, b2,
          noise_q, noise_qdot, dropped, controller, last, tau, saturate, joints, gears,
          columns, bounds_type): every argument by keyword (atls.sim.cycle.KernelBuffers names them) */
static int Kernel_init(Kernel *s, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"n", "n_samples", "width", "t0", "T", "table", "qpos", "qvel", "ctrl", "g", "v", "a",
                             "q", "qdot", "b1", "b2", "noise_q", "noise_qdot", "dropped", "controller", "last",
                             "tau", "saturate", "joints", "gears", "columns", "bounds_type", NULL};
    PyObject *o[NARR], *ctl, *last, *tau, *joint, *gear, *columns, *btype;
    Py_ssize_t n, ns, width;
    double t0, T;
    int saturate, i;

    if (s->initialised) {
        PyErr_SetString(PyExc_RuntimeError, "a Kernel is initialised once");
        return -1;
    }
    s->initialised = 1; /* also after a failed attempt: what it acquired is released by the dealloc only */
    /* keyword-only ("$"): every buffer named at the call, none placed by position */
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "|$nnnddOOOOOOOOOOOOOOOOOpOOOO", kwlist, &n, &ns, &width, &t0, &T,
                                     &o[A_TABLE], &o[A_QPOS], &o[A_QVEL], &o[A_CTRL], &o[A_G], &o[A_V], &o[A_A],
                                     &o[A_Q], &o[A_QDOT], &o[A_B1], &o[A_B2], &o[A_NQ], &o[A_NQD], &o[A_DROP], &ctl,
                                     &last, &tau, &saturate, &joint, &gear, &columns, &btype))
        return -1;
    for (i = 0; kwlist[i] != NULL; i++) {
        if (kwds == NULL || PyDict_GetItemString(kwds, kwlist[i]) == NULL) {
            PyErr_Format(PyExc_TypeError, "Kernel() needs the keyword argument %s", kwlist[i]);
            return -1;
        }
    }
    if (n <= 0 || ns < 0 || width < NSCAL + 9 * n) {
        PyErr_SetString(PyExc_ValueError, "need n > 0, n_samples >= 0 and a row of every signal");
        return -1;
    }
    if (!PyType_Check(btype) || !PyType_IsSubtype((PyTypeObject *)btype, &PyTuple_Type)) {
        PyErr_SetString(PyExc_TypeError, "bounds_type must be a tuple subclass");
        return -1;
    }
    s->n = n;
    s->n_samples = ns;
    s->width = width;
    s->t0 = t0;
    s->T = T;
    {
        const Py_ssize_t counts[NARR] = {ns * width, n, n, 0, 3 * n, n, n, n, n, n, n, ns * n, ns * n, ns};
        const int writable[NARR] = {1, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0};
        for (i = 0; i < NARR; i++) {
            if (i >= A_NQ && o[i] == Py_None)
                continue; /* no noise, no dropouts */
            if (get_array(&s->arr[i], o[i], counts[i], writable[i], i == A_DROP, arr_names[i]) < 0)
                return -1;
            s->have[i] = 1;
        }
    }
    if (s->have[A_NQ] != s->have[A_NQD]) {
        PyErr_SetString(PyExc_ValueError, "noise_q and noise_qdot go together");
        return -1;
    }
    s->vec = PyMem_Calloc((size_t)NVEC * (size_t)n, sizeof(double));
    if (s->vec == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    if (copy_in(ctl, VEC(s, P_KP), 5 * n, "controller") < 0 || copy_in(last, VEC(s, S_LASTQ), 2 * n, "last") < 0 ||
        copy_in(tau, VEC(s, S_TAU), n, "tau") < 0)
        return -1;
    if (set_actuators(s, joint, gear) < 0 || set_columns(s, columns) < 0)
        return -1;
    s->saturate = saturate;
    s->bounds_type = (PyTypeObject *)Py_NewRef(btype);
    s->k = 0;
    s->t = t0;
    return 0;
}

/* use_kbe(params): the KBE's kp, kv, friction, torque range and velocity range, a (7, n) array */
static PyObject *Kernel_use_kbe(Kernel *s, PyObject *params)
{
    if (copy_in(params, VEC(s, K_KP), 7 * s->n, "params") < 0)
        return NULL;
    s->have_kbe = 1;
    Py_RETURN_NONE;
}

static int finite_norm(const double *a, const double *b, Py_ssize_t n)
{
    double sa = 0.0, sb = 0.0;
    Py_ssize_t i;
    for (i = 0; i < n; i++) {
        sa += a[i] * a[i];
        if (b != NULL)
            sb += b[i] * b[i];
    }
    return isfinite(sa + sb);
}

/* measure() -> (k, t): this sample's index and instant t0 + k T, and the measured (q, qdot) */
static PyObject *Kernel_measure(Kernel *s, PyObject *noargs)
{
    const Py_ssize_t n = s->n, k = s->k;
    const double *qpos = D(s, A_QPOS), *qvel = D(s, A_QVEL);
    double *q = D(s, A_Q), *qdot = D(s, A_QDOT), *lq = VEC(s, S_LASTQ), *lqd = VEC(s, S_LASTQD);
    Py_ssize_t i;

    if (k >= s->n_samples) {
        PyErr_SetString(PyExc_IndexError, "every sample of the log has been taken");
        return NULL;
    }
    s->t = s->t0 + (double)k * s->T;
    if (!s->have[A_NQ]) {
        memcpy(q, qpos, (size_t)n * sizeof(double));
        memcpy(qdot, qvel, (size_t)n * sizeof(double));
    } else {
        const double *nq = D(s, A_NQ) + k * n, *nqd = D(s, A_NQD) + k * n;
        for (i = 0; i < n; i++) {
            q[i] = qpos[i] + nq[i];
            qdot[i] = qvel[i] + nqd[i];
        }
        if (s->have[A_DROP] && ((const unsigned char *)s->arr[A_DROP].buf)[k])
            for (i = 0; i < n; i++)
                q[i] = NAN;
    }
    if (!finite_norm(q, qdot, n)) {
        s->dropouts++;
        memcpy(q, lq, (size_t)n * sizeof(double));
        memcpy(qdot, lqd, (size_t)n * sizeof(double));
    } else {
        memcpy(lq, q, (size_t)n * sizeof(double));
        memcpy(lqd, qdot, (size_t)n * sizeof(double));
    }
    return Py_BuildValue("(nd)", k, s->t);
}

static int as_double(PyObject *o, double *out)
{
    *out = PyFloat_AsDouble(o);
    return !(*out == -1.0 && PyErr_Occurred());
}

/* eqs. (3)-(4) from g = [Gamma, Gamma', Gamma'']: v = Gamma' xdot (where v is not NULL) and
   a = Gamma'' xdot^2, plus Gamma' xddot where with_xddot (without it: the RNEA input of (11));
   the operations in the order of atls.paths.joint_reference */
static void joint_reference(const double *g, Py_ssize_t n, double xdot, double xddot, int with_xddot, double *v,
                            double *a)
{
    const double *g1 = g + n, *g2 = g + 2 * n, xx = xdot * xdot;
    Py_ssize_t i;
    for (i = 0; i < n; i++) {
        if (v != NULL)
            v[i] = g1[i] * xdot;
        a[i] = g2[i] * xx;
        if (with_xddot)
            a[i] = a[i] + g1[i] * xddot;
    }
}

/* pre(xdot): v = Gamma' xdot, a = Gamma'' xdot^2 (the RNEA inputs of (10)-(11)) */
static PyObject *Kernel_pre(Kernel *s, PyObject *arg)
{
    double xdot;
    if (!as_double(arg, &xdot))
        return NULL;
    joint_reference(D(s, A_G), s->n, xdot, 0.0, 0, D(s, A_V), D(s, A_A));
    Py_RETURN_NONE;
}

/* reference(xdot, xddot): qdot_d = Gamma' xdot (3) into v, qddot_d = Gamma'' xdot^2 + Gamma' xddot (4) into a */
static PyObject *Kernel_reference(Kernel *s, PyObject *const *args, Py_ssize_t nargs)
{
    double xdot, xddot;
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "reference(xdot, xddot)");
        return NULL;
    }
    if (!as_double(args[0], &xdot) || !as_double(args[1], &xddot))
        return NULL;
    joint_reference(D(s, A_G), s->n, xdot, xddot, 1, D(s, A_V), D(s, A_A));
    Py_RETURN_NONE;
}

/* a vector argument: the registered array itself (the exporter its buffer holds; no copy), or a
   C-contiguous float64 of n values */
static const double *vector_arg(PyObject *obj, PyObject *registered, const double *buf, Py_buffer *view,
                                int *held, Py_ssize_t n, const char *name)
{
    if (obj == registered)
        return buf;
    if (get_array(view, obj, n, 0, 0, name) < 0)
        return NULL;
    *held = 1;
    return (const double *)view->buf;
}

/* eqs. (12)-(13), as atls.bounds.acceleration_bounds */
static void acceleration_bounds(const double *b1, const double *b2, const double *lo, const double *hi,
                                Py_ssize_t n, double *u_min, double *u_max)
{
    double umax = INFINITY, umin = -INFINITY;
    Py_ssize_t i;
    for (i = 0; i < n; i++) {
        double b1i = b1[i], b2i = b2[i], phi, psi;
        if (b1i != b1i || b2i != b2i) {
            *u_min = *u_max = NAN;
            return;
        }
        if (b1i > 0.0) {
            phi = (hi[i] - b2i) / b1i;
            psi = (lo[i] - b2i) / b1i;
        } else if (b1i < 0.0) {
            phi = (lo[i] - b2i) / b1i;
            psi = (hi[i] - b2i) / b1i;
        } else {
            if (b2i < lo[i] || b2i > hi[i]) {
                *u_min = INFINITY;
                *u_max = -INFINITY;
                return;
            }
            continue;
        }
        if (phi < umax)
            umax = phi;
        if (psi > umin)
            umin = psi;
    }
    *u_min = umin;
    *u_max = umax;
}

/* eqs. (14)-(15), as atls.bounds.velocity_bound */
static double velocity_bound(const double *g1, const double *lo, const double *hi, Py_ssize_t n)
{
    double vmax = INFINITY;
    Py_ssize_t i;
    for (i = 0; i < n; i++) {
        double rho;
        if (g1[i] > 0.0)
            rho = hi[i] / g1[i];
        else if (g1[i] < 0.0)
            rho = lo[i] / g1[i];
        else
            continue;
        if (rho < vmax)
            vmax = rho;
    }
    return vmax;
}

static PyObject *new_bounds(Kernel *s, double u_min, double u_max, double v_min, double v_max)
{
    const double v[4] = {u_min, u_max, v_min, v_max};
    PyObject *b = s->bounds_type->tp_alloc(s->bounds_type, 4);
    int i;
    if (b == NULL)
        return NULL;
    for (i = 0; i < 4; i++) {
        PyObject *f = PyFloat_FromDouble(v[i]);
        if (f == NULL) {
            Py_DECREF(b);
            return NULL;
        }
        PyTuple_SET_ITEM(b, i, f);
    }
    return b;
}

/* bounds(h, rnea, q, qdot) -> Bounds(U^-, U^+, 0, xdot^+): b1 = h (10), b2 = rnea + F v + Kp (Gamma - q)
   + Kv (v - qdot) (11), then (12)-(15) */
static PyObject *Kernel_bounds(Kernel *s, PyObject *const *args, Py_ssize_t nargs)
{
    const Py_ssize_t n = s->n;
    const double *g0 = D(s, A_G), *g1 = D(s, A_G) + n, *v = D(s, A_V), *h, *rn, *q, *qdot;
    const double *kp = VEC(s, K_KP), *kv = VEC(s, K_KV), *f = VEC(s, K_FRIC);
    double *b1 = D(s, A_B1), *b2 = D(s, A_B2), u_min, u_max;
    Py_buffer view[4];
    int held[4] = {0, 0, 0, 0}, i;
    Py_ssize_t j;

    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "bounds(h, rnea, q, qdot)");
        return NULL;
    }
    if (!s->have_kbe) {
        PyErr_SetString(PyExc_RuntimeError, "use_kbe() first");
        return NULL;
    }
    h = vector_arg(args[0], NULL, NULL, &view[0], &held[0], n, "h");
    rn = h == NULL ? NULL : vector_arg(args[1], NULL, NULL, &view[1], &held[1], n, "rnea");
    q = rn == NULL ? NULL : vector_arg(args[2], s->arr[A_Q].obj, D(s, A_Q), &view[2], &held[2], n, "q");
    qdot = q == NULL ? NULL : vector_arg(args[3], s->arr[A_QDOT].obj, D(s, A_QDOT), &view[3], &held[3], n, "qdot");
    if (qdot != NULL) {
        for (j = 0; j < n; j++) {
            double e;
            b1[j] = h[j];                  /* eq. (10) */
            e = rn[j] + f[j] * v[j];       /* eq. (11), the model terms */
            e = e + (g0[j] - q[j]) * kp[j]; /* + Kp e */
            b2[j] = e + (v[j] - qdot[j]) * kv[j]; /* + Kv edot */
        }
    }
    for (i = 0; i < 4; i++)
        if (held[i])
            PyBuffer_Release(&view[i]);
    if (qdot == NULL)
        return NULL;
    acceleration_bounds(b1, b2, VEC(s, K_TMIN), VEC(s, K_TMAX), n, &u_min, &u_max);
    return new_bounds(s, u_min, u_max, 0.0, velocity_bound(g1, VEC(s, K_QDMIN), VEC(s, K_QDMAX), n));
}

/* the scalar fields of a PathSample (x, xdot, xddot, r, rdot, bounds, infeasible, ...) */
typedef struct {
    double x, xdot, xddot, r, rdot, b[4], infeasible;
} Fields;

static int read_sample(PyObject *ps, Fields *f)
{
    PyObject *bounds;
    int inf, i;
    if (!PyTuple_Check(ps) || PyTuple_GET_SIZE(ps) < 7) {
        PyErr_SetString(PyExc_TypeError, "a scaler must return a PathSample");
        return -1;
    }
    if (!as_double(PyTuple_GET_ITEM(ps, 0), &f->x) || !as_double(PyTuple_GET_ITEM(ps, 1), &f->xdot) ||
        !as_double(PyTuple_GET_ITEM(ps, 2), &f->xddot) || !as_double(PyTuple_GET_ITEM(ps, 3), &f->r) ||
        !as_double(PyTuple_GET_ITEM(ps, 4), &f->rdot))
        return -1;
    bounds = PySequence_Fast(PyTuple_GET_ITEM(ps, 5), "PathSample.bounds must be a sequence");
    if (bounds == NULL)
        return -1;
    if (PySequence_Fast_GET_SIZE(bounds) != 4) {
        Py_DECREF(bounds);
        PyErr_SetString(PyExc_TypeError, "PathSample.bounds must hold 4 values");
        return -1;
    }
    for (i = 0; i < 4; i++)
        if (!as_double(PySequence_Fast_GET_ITEM(bounds, i), &f->b[i])) {
            Py_DECREF(bounds);
            return -1;
        }
    Py_DECREF(bounds);
    inf = PyObject_IsTrue(PyTuple_GET_ITEM(ps, 6));
    if (inf < 0)
        return -1;
    f->infeasible = inf ? 1.0 : 0.0;
    return 0;
}

/* eq. (6) on the command tc (a non-finite command holds the previous torque), data.ctrl, the log row */
static void apply_and_log(Kernel *s, const Fields *f, double *row)
{
    const Py_ssize_t n = s->n;
    const double *tc = row + s->col[V_TC], *lo = VEC(s, P_TMIN), *hi = VEC(s, P_TMAX);
    double *tau = VEC(s, S_TAU), *ctrl = D(s, A_CTRL);
    Py_ssize_t i;

    if (!finite_norm(tc, NULL, n)) {
        s->held++;
    } else if (s->saturate) {
        for (i = 0; i < n; i++) { /* as np.minimum, then np.maximum */
            double o = tc[i] < hi[i] ? tc[i] : hi[i];
            tau[i] = o > lo[i] ? o : lo[i];
        }
    } else {
        memcpy(tau, tc, (size_t)n * sizeof(double));
    }
    if (s->identity) {
        memcpy(ctrl, tau, (size_t)n * sizeof(double));
    } else {
        for (i = 0; i < s->nu; i++)
            ctrl[i] = tau[s->joint[i]] / s->gear[i];
    }
    row[s->col[C_T]] = s->t;
    row[s->col[C_R]] = f->r;
    row[s->col[C_RDOT]] = f->rdot;
    row[s->col[C_X]] = f->x;
    row[s->col[C_XDOT]] = f->xdot;
    row[s->col[C_XDDOT]] = f->xddot;
    for (i = 0; i < 4; i++)
        row[s->col[C_UMIN + i]] = f->b[i];
    row[s->col[C_INF]] = f->infeasible;
    memcpy(row + s->col[V_Q], D(s, A_QPOS), (size_t)n * sizeof(double));
    memcpy(row + s->col[V_QDOT], D(s, A_QVEL), (size_t)n * sizeof(double));
    memcpy(row + s->col[V_QM], D(s, A_Q), (size_t)n * sizeof(double));
    memcpy(row + s->col[V_QDM], D(s, A_QDOT), (size_t)n * sizeof(double));
    memcpy(row + s->col[V_QD], D(s, A_G), (size_t)n * sizeof(double));
    memcpy(row + s->col[V_QDD], D(s, A_V), (size_t)n * sizeof(double));
    memcpy(row + s->col[V_TAU], tau, (size_t)n * sizeof(double));
    s->k++;
}

static double *current_row(Kernel *s)
{
    if (s->k >= s->n_samples) {
        PyErr_SetString(PyExc_IndexError, "every sample of the log has been taken");
        return NULL;
    }
    return D(s, A_TABLE) + s->k * s->width;
}

/* finish(ps): (4) and tau = b1 xddot + b2 (9) from the terms in g, v, b1, b2; then apply_and_log */
static PyObject *Kernel_finish(Kernel *s, PyObject *ps)
{
    const Py_ssize_t n = s->n;
    const double *b1 = D(s, A_B1), *b2 = D(s, A_B2);
    double *row = current_row(s), *tc;
    Fields f;
    Py_ssize_t i;

    if (row == NULL || read_sample(ps, &f) < 0)
        return NULL;
    joint_reference(D(s, A_G), n, f.xdot, f.xddot, 1, NULL, row + s->col[V_QDDD]); /* eq. (4) */
    tc = row + s->col[V_TC];
    for (i = 0; i < n; i++)
        tc[i] = b1[i] * f.xddot + b2[i]; /* eq. (9) */
    apply_and_log(s, &f, row);
    Py_RETURN_NONE;
}

/* finish_command(ps, rnea): tau = rnea + F qdot_d + Kp (q_d - q) + Kv (qdot_d - qdot) (8), with
   q_d = g[0], qdot_d = v, qddot_d = a (reference()) and rnea = RNEA(q_d, qdot_d, qddot_d) */
static PyObject *Kernel_finish_command(Kernel *s, PyObject *const *args, Py_ssize_t nargs)
{
    const Py_ssize_t n = s->n;
    const double *g0 = D(s, A_G), *v = D(s, A_V), *q = D(s, A_Q), *qdot = D(s, A_QDOT);
    const double *kp = VEC(s, P_KP), *kv = VEC(s, P_KV), *fr = VEC(s, P_FRIC), *rn;
    double *row, *tc;
    Py_buffer view;
    int held = 0;
    Fields f;
    Py_ssize_t i;

    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "finish_command(ps, rnea)");
        return NULL;
    }
    row = current_row(s);
    if (row == NULL || read_sample(args[0], &f) < 0)
        return NULL;
    rn = vector_arg(args[1], NULL, NULL, &view, &held, n, "rnea");
    if (rn == NULL)
        return NULL;
    tc = row + s->col[V_TC];
    for (i = 0; i < n; i++) {
        double t = rn[i] + fr[i] * v[i];
        t = t + kp[i] * (g0[i] - q[i]);
        tc[i] = t + kv[i] * (v[i] - qdot[i]);
    }
    if (held)
        PyBuffer_Release(&view);
    memcpy(row + s->col[V_QDDD], D(s, A_A), (size_t)n * sizeof(double));
    apply_and_log(s, &f, row);
    Py_RETURN_NONE;
}

static PyObject *Kernel_get_k(Kernel *s, void *c) { return PyLong_FromSsize_t(s->k); }
static PyObject *Kernel_get_dropouts(Kernel *s, void *c) { return PyLong_FromLongLong(s->dropouts); }
static PyObject *Kernel_get_held(Kernel *s, void *c) { return PyLong_FromLongLong(s->held); }

static PyMethodDef Kernel_methods[] = {
    {"use_kbe", (PyCFunction)Kernel_use_kbe, METH_O,
     "use_kbe(params): the KBE's kp, kv, friction, tau_min, tau_max, qdot_min, qdot_max as a (7, n) array"},
    {"measure", (PyCFunction)Kernel_measure, METH_NOARGS, "measure() -> (k, t): the sample's measurement into q, qdot"},
    {"pre", (PyCFunction)Kernel_pre, METH_O, "pre(xdot): v = Gamma' xdot, a = Gamma'' xdot^2"},
    {"bounds", (PyCFunction)(void (*)(void))Kernel_bounds, METH_FASTCALL,
     "bounds(h, rnea, q, qdot) -> Bounds: b1 (10), b2 (11) into b1, b2; then (12)-(15)"},
    {"reference", (PyCFunction)(void (*)(void))Kernel_reference, METH_FASTCALL,
     "reference(xdot, xddot): qdot_d (3) into v, qddot_d (4) into a"},
    {"finish", (PyCFunction)Kernel_finish, METH_O,
     "finish(ps): (4), (9) from the terms in g, v, b1, b2; (6), data.ctrl, the log row"},
    {"finish_command", (PyCFunction)(void (*)(void))Kernel_finish_command, METH_FASTCALL,
     "finish_command(ps, rnea): (8) on Pinocchio's RNEA; (6), data.ctrl, the log row"},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef Kernel_getset[] = {
    {"k", (getter)Kernel_get_k, NULL, "samples finished (rows written)", NULL},
    {"dropouts", (getter)Kernel_get_dropouts, NULL, "measurements replaced by the last finite one", NULL},
    {"held", (getter)Kernel_get_held, NULL, "samples whose non-finite torque command was held", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject KernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "atls._ccycle.Kernel",
    .tp_basicsize = sizeof(Kernel),
    .tp_dealloc = (destructor)Kernel_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The arithmetic of one control sample (see atls/cycle.py).",
    .tp_methods = Kernel_methods,
    .tp_getset = Kernel_getset,
    .tp_init = (initproc)Kernel_init,
    .tp_new = PyType_GenericNew,
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "atls._ccycle",
                                    "The arithmetic of one control sample, in C.", -1, NULL};

PyMODINIT_FUNC PyInit__ccycle(void)
{
    PyObject *mod;
    if (PyType_Ready(&KernelType) < 0)
        return NULL;
    mod = PyModule_Create(&module);
    if (mod == NULL)
        return NULL;
    if (PyModule_AddIntConstant(mod, "CYCLE_VERSION", CYCLE_VERSION) < 0 ||
        PyModule_AddObjectRef(mod, "Kernel", (PyObject *)&KernelType) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
