/*
 * The ATLS filter's core in C: eqs. (17)-(31) of Gerelli & Guarino Lo Bianco,
 * IEEE TIE 56(10), 2009.  Operation for operation the same arithmetic as
 * atls.pathfilter (the pieces every path filter shares), atls.filter.control_law
 * (law C) and atls.filter.PyCore (the step); those are the reference and document
 * every case.  The tests and an import-time check prove identical bits.  It
 * exists for speed: one filter cycle costs about a fifth of the Python one.
 *
 * Identical bits need IEEE double arithmetic without contraction: a fused
 * multiply-add rounds once where Python rounds twice, and the double-word state
 * (two_sum) is only error-free without it.  pyproject.toml compiles with
 * -ffp-contract=off; fast-math is refused here.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#ifdef __FAST_MATH__
#error "atls._cfilter must not be compiled with -ffast-math: its bits must equal the Python core's"
#endif
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

#define CORE_VERSION 2 /* atls.filter.CORE_VERSION */

/* atls.pathfilter's constants */
static const double ACCEL_CAP = 1e9;
static const double ACCEL_LIMIT = 1e30;
static const double U_TINY = 1e-100;
static const double ZERO_MARGIN = 1e-9;
static const double V_LIMIT = 1e100;
static const double VEL_RTOL = 1e-12;
static const double FAR = 1e100;

/* ------------------------------------------------------------ atls.pathfilter */

static void two_sum(double a, double b, double *s, double *e)
{
    double ss = a + b, bb = ss - a;
    *s = ss;
    *e = (a - (ss - bb)) + (b - bb);
}

static double accel_bound(double u)
{
    if (-U_TINY < u && u < U_TINY)
        return u * 0.0;
    if (ACCEL_LIMIT < u && u < INFINITY)
        return ACCEL_LIMIT;
    if (-INFINITY < u && u < -ACCEL_LIMIT)
        return -ACCEL_LIMIT;
    return u;
}

static void accel_range(double u_min, double u_max, double *lo, double *hi)
{
    double big = ACCEL_CAP;
    if (-ACCEL_LIMIT <= u_min && u_min <= -U_TINY && U_TINY <= u_max && u_max <= ACCEL_LIMIT) {
        *lo = u_min;
        *hi = u_max;
        return;
    }
    u_min = accel_bound(u_min);
    u_max = accel_bound(u_max);
    if (-INFINITY < u_min && u_min < INFINITY && fabs(u_min) > big)
        big = fabs(u_min);
    if (-INFINITY < u_max && u_max < INFINITY && fabs(u_max) > big)
        big = fabs(u_max);
    if (u_min == INFINITY)
        u_min = big;
    else if (u_min == -INFINITY)
        u_min = -big;
    if (u_max == INFINITY)
        u_max = big;
    else if (u_max == -INFINITY)
        u_max = -big;
    *lo = u_min;
    *hi = u_max;
}

static double zero_margin(double u_min, double u_max)
{
    double a = fabs(u_min), b = fabs(u_max);
    double margin = ZERO_MARGIN * (a > b ? a : b);
    return margin < ZERO_MARGIN ? ZERO_MARGIN : margin;
}

static void widen_to_zero(double u_min, double u_max, double *lo, double *hi)
{
    double margin = zero_margin(u_min, u_max);
    *lo = u_min < -margin ? u_min : -margin;
    *hi = u_max > margin ? u_max : margin;
}

static double midpoint_input(double u_min, double u_max, double xdot, double v_min, double v_max, double T)
{
    double u = 0.5 * (u_min + u_max);
    double lo = (v_min - xdot) / T;
    double hi = (v_max - xdot) / T;
    u = u < lo ? lo : (u > hi ? hi : u);
    return u < -ACCEL_LIMIT ? -ACCEL_LIMIT : (u > ACCEL_LIMIT ? ACCEL_LIMIT : u);
}

static double keep_velocity(double u, double xdot, double rdot, double u_min, double u_max, double v_min,
                            double v_max, double T)
{
    double nxt = xdot + T * u, tol, g;
    if (v_min <= nxt && nxt <= v_max)
        return u;
    tol = VEL_RTOL * (fabs(xdot) + fabs(rdot) + fabs(T * u));
    if (nxt > (v_max > xdot ? v_max : xdot) + tol)
        g = (v_max - xdot) / T;
    else if (nxt < (v_min < xdot ? v_min : xdot) - tol)
        g = (v_min - xdot) / T;
    else
        return u;
    return g < u_min ? u_min : (g > u_max ? u_max : g);
}

static double far_input(double y, double ydot, double rdot, double u_min, double u_max, double v_min,
                        double v_max, double T)
{
    double v = y > 0.0 ? v_min : v_max;
    double u = (v - (ydot + rdot)) / T;
    return u < u_min ? u_min : (u > u_max ? u_max : u);
}

/* BoundConditioner: the held values l[0..3] and this sample's conditioned bounds */
static void condition_bounds(double *l, double b0, double b1, double b2, double b3, double *u_min,
                             double *u_max, double *v_min, double *v_max)
{
    if (b0 == b0) l[0] = b0;
    if (b1 == b1) l[1] = b1;
    if (b2 < V_LIMIT) l[2] = b2 <= -V_LIMIT ? -INFINITY : b2;
    if (b3 > -V_LIMIT) l[3] = b3 >= V_LIMIT ? INFINITY : b3;
    accel_range(l[0], l[1], u_min, u_max);
    *v_min = l[2];
    *v_max = l[3] < l[2] ? l[2] : l[3];
}

typedef struct {
    double r, rdot;
    int have;
} RefHold;

static void reference_hold(RefHold *h, double *r, double *rdot, double x, double T)
{
    if (-INFINITY < *r && *r < INFINITY && -INFINITY < *rdot && *rdot < INFINITY) {
        h->have = 1;
        if (*rdot > V_LIMIT)
            *rdot = V_LIMIT;
        else if (*rdot < -V_LIMIT)
            *rdot = -V_LIMIT;
    } else if (h->have) {
        *r = h->r + T * h->rdot;
        *rdot = h->rdot;
    } else {
        *r = x;
        *rdot = 0.0;
    }
    h->r = *r;
    h->rdot = *rdot;
}

typedef struct {
    double x, x_lo, xdot, xdot_lo;
} PathState;

/* PathState.advance: (17) in doubles, as the paper writes it */
static void state_advance(PathState *st, double u, double T)
{
    st->x = st->x + T * st->xdot + 0.5 * T * T * u;
    st->xdot = st->xdot + T * u;
}

/* CompensatedState.advance: (17) with its rounding kept in the low words */
static void state_advance_compensated(PathState *st, double u, double T)
{
    double x, v, e;
    two_sum(st->x, T * st->xdot + 0.5 * T * T * u, &x, &e);
    two_sum(x, st->x_lo + (e + T * st->xdot_lo), &st->x, &st->x_lo);
    two_sum(st->xdot, T * u, &v, &e);
    two_sum(v, st->xdot_lo + e, &st->xdot, &st->xdot_lo);
}

/* ------------------------------------------------------------ atls.filter */

/* eqs. (18)-(30) for u_min < 0 < u_max; see atls.filter.control_law */
static double control_law(double y, double ydot, double rdot, double u_min, double u_max,
                          double v_min, double v_max, double T)
{
    double z_plus, z_minus, c, s, alpha, beta, z, gamma, abs_gamma, m, half_m1, zt, w, zdot, sigma;
    int right;

    if (y > FAR || y < -FAR)
        return far_input(y, ydot, rdot, u_min, u_max, v_min, v_max, T);
    if (v_max == INFINITY) {
        z_plus = -INFINITY;
    } else {
        double zd_plus = -(v_max - rdot) / (T * u_min);
        c = ceil(zd_plus);
        z_plus = -c * (zd_plus - (c - 1.0) * 0.5);
    }
    if (v_min == -INFINITY) {
        z_minus = INFINITY;
    } else {
        double zd_minus = (v_min - rdot) / (T * u_max);
        c = ceil(-zd_minus);
        z_minus = c * (-zd_minus - (c - 1.0) * 0.5);
    }
    s = y / T + ydot * 0.5;
    right = s > 0.0;
    if (right) {
        alpha = u_max;
        beta = u_min;
    } else {
        alpha = u_min;
        beta = u_max;
    }
    z = fabs(s) / (T * alpha);
    gamma = z < z_plus ? z_plus : (z > z_minus ? z_minus : z);
    abs_gamma = fabs(gamma);
    m = floor((1.0 + sqrt(1.0 + 8.0 * abs_gamma)) * 0.5);
    half_m1 = (m - 1.0) * 0.5;
    if (gamma > 0.0)
        zt = -gamma / m - half_m1;
    else if (gamma < 0.0)
        zt = -gamma / m + half_m1;
    else
        zt = 0.0;
    w = ydot / (T * fabs(alpha));
    if ((right && w <= zt) || (!right && w >= zt)) {
        zdot = w;
    } else {
        double abs_beta = fabs(beta);
        zdot = ydot / (T * abs_beta) + (half_m1 + abs_gamma / m) * (alpha + beta) / abs_beta;
    }
    sigma = zdot - zt;
    if (sigma >= 0.0)
        return u_min * (sigma < 1.0 ? sigma : 1.0);
    return -u_max * (sigma > -1.0 ? sigma : -1.0);
}

typedef struct {
    PyObject_HEAD
    double T;
    int compensated;
    PathState st;
    RefHold ref;
    double held[4];
    PyTypeObject *sample_type;
} Core;

static void core_reset_state(Core *self, double x0, double xdot0)
{
    self->st.x = x0;
    self->st.x_lo = 0.0;
    self->st.xdot = xdot0;
    self->st.xdot_lo = 0.0;
    self->ref.r = 0.0;
    self->ref.rdot = 0.0;
    self->ref.have = 0;
    self->held[0] = 0.0;
    self->held[1] = 0.0;
    self->held[2] = -INFINITY;
    self->held[3] = INFINITY;
}

static int Core_init(Core *self, PyObject *args, PyObject *kwds)
{
    double T, x0, xdot0;
    PyObject *sample_type;
    int compensated = 0;
    if (!PyArg_ParseTuple(args, "dddO|p", &T, &x0, &xdot0, &sample_type, &compensated))
        return -1;
    if (!PyType_Check(sample_type) || !PyType_IsSubtype((PyTypeObject *)sample_type, &PyTuple_Type)) {
        PyErr_SetString(PyExc_TypeError, "sample_type must be a tuple subclass");
        return -1;
    }
    self->T = T;
    self->compensated = compensated;
    Py_XSETREF(self->sample_type, (PyTypeObject *)Py_NewRef(sample_type));
    core_reset_state(self, x0, xdot0);
    return 0;
}

static void Core_dealloc(Core *self)
{
    Py_XDECREF(self->sample_type);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *Core_reset(Core *self, PyObject *args)
{
    double x0, xdot0;
    if (!PyArg_ParseTuple(args, "dd", &x0, &xdot0))
        return NULL;
    core_reset_state(self, x0, xdot0);
    Py_RETURN_NONE;
}

/* what atls.filter._arg accepts: floats and anything with __float__ or __index__ */
static int as_double(PyObject *o, double *out)
{
    *out = PyFloat_AsDouble(o);
    return !(*out == -1.0 && PyErr_Occurred());
}

static int bounds_args(PyObject *bounds, double *b)
{
    PyObject *t = PyTuple_Check(bounds) ? Py_NewRef(bounds) : PySequence_Tuple(bounds);
    int ok;
    if (t == NULL)
        return 0;
    if (PyTuple_GET_SIZE(t) != 4) {
        Py_DECREF(t);
        PyErr_SetString(PyExc_TypeError, "bounds must hold 4 values (u_min, u_max, v_min, v_max)");
        return 0;
    }
    ok = as_double(PyTuple_GET_ITEM(t, 0), &b[0]) && as_double(PyTuple_GET_ITEM(t, 1), &b[1]) &&
         as_double(PyTuple_GET_ITEM(t, 2), &b[2]) && as_double(PyTuple_GET_ITEM(t, 3), &b[3]);
    Py_DECREF(t);
    return ok;
}

/* atls.filter.PyCore.step */
static PyObject *Core_step(Core *self, PyObject *const *args, Py_ssize_t nargs)
{
    double T = self->T, x, xdot, r, rdot, b[4], u_min, u_max, v_min, v_max, y, ydot, u;
    int infeasible = 0;
    PyObject *sample;

    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "step(r, rdot, bounds) takes 3 arguments");
        return NULL;
    }
    if (!as_double(args[0], &r) || !as_double(args[1], &rdot) || !bounds_args(args[2], b))
        return NULL;
    x = self->st.x;
    xdot = self->st.xdot;
    reference_hold(&self->ref, &r, &rdot, x, T);
    condition_bounds(self->held, b[0], b[1], b[2], b[3], &u_min, &u_max, &v_min, &v_max);
    /* eq. (31) */
    if (rdot > v_max) rdot = v_max;
    else if (rdot < v_min) rdot = v_min;
    if (self->compensated) {
        y = (x - r) + self->st.x_lo;
        ydot = (xdot - rdot) + self->st.xdot_lo;
    } else {
        y = x - r;
        ydot = xdot - rdot;
    }

    if (u_min < 0.0 && 0.0 < u_max) {
        u = control_law(y, ydot, rdot, u_min, u_max, v_min, v_max, T);
        u = keep_velocity(u, xdot, rdot, u_min, u_max, v_min, v_max, T);
    } else if (u_min <= u_max) {
        double lo, hi;
        widen_to_zero(u_min, u_max, &lo, &hi);
        u = control_law(y, ydot, rdot, lo, hi, v_min, v_max, T);
        u = u < u_min ? u_min : (u > u_max ? u_max : u);
        u = keep_velocity(u, xdot, rdot, u_min, u_max, v_min, v_max, T);
    } else {
        infeasible = 1;
        u = midpoint_input(u_min, u_max, xdot, v_min, v_max, T);
    }
    if (self->compensated) /* eq. (17) */
        state_advance_compensated(&self->st, u, T);
    else
        state_advance(&self->st, u, T);

    sample = self->sample_type->tp_alloc(self->sample_type, 4);
    if (sample == NULL)
        return NULL;
    PyTuple_SET_ITEM(sample, 0, PyFloat_FromDouble(x));
    PyTuple_SET_ITEM(sample, 1, PyFloat_FromDouble(xdot));
    PyTuple_SET_ITEM(sample, 2, PyFloat_FromDouble(u));
    PyTuple_SET_ITEM(sample, 3, Py_NewRef(infeasible ? Py_True : Py_False));
    return sample;
}

static PyObject *Core_get_x(Core *self, void *closure) { return PyFloat_FromDouble(self->st.x); }
static PyObject *Core_get_xdot(Core *self, void *closure) { return PyFloat_FromDouble(self->st.xdot); }
static PyObject *Core_get_T(Core *self, void *closure) { return PyFloat_FromDouble(self->T); }
static PyObject *Core_get_compensated(Core *self, void *closure) { return PyBool_FromLong(self->compensated); }

static PyGetSetDef Core_getset[] = {
    {"x", (getter)Core_get_x, NULL, "x_k", NULL},
    {"xdot", (getter)Core_get_xdot, NULL, "xdot_k", NULL},
    {"T", (getter)Core_get_T, NULL, "sampling time", NULL},
    {"compensated", (getter)Core_get_compensated, NULL, "double-word state (17)", NULL},
    {NULL},
};

static PyMethodDef Core_methods[] = {
    {"step", (PyCFunction)(void (*)(void))Core_step, METH_FASTCALL, "step(r, rdot, bounds) -> Sample"},
    {"reset", (PyCFunction)Core_reset, METH_VARARGS, "reset(x0, xdot0)"},
    {NULL},
};

static PyTypeObject CoreType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "atls._cfilter.Core",
    .tp_basicsize = sizeof(Core),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Core(T, x0, xdot0, sample_type, compensated=False): the ATLS filter's state and step, eqs. (17)-(31)",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Core_init,
    .tp_dealloc = (destructor)Core_dealloc,
    .tp_methods = Core_methods,
    .tp_getset = Core_getset,
};

static PyObject *py_control_law(PyObject *mod, PyObject *args)
{
    double y, ydot, rdot, u_min, u_max, v_min, v_max, T;
    if (!PyArg_ParseTuple(args, "dddddddd", &y, &ydot, &rdot, &u_min, &u_max, &v_min, &v_max, &T))
        return NULL;
    return PyFloat_FromDouble(control_law(y, ydot, rdot, u_min, u_max, v_min, v_max, T));
}

static PyMethodDef module_methods[] = {
    {"control_law", py_control_law, METH_VARARGS, "control_law(y, ydot, rdot, u_min, u_max, v_min, v_max, T)"},
    {NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_cfilter", "The ATLS filter's core in C (see atls.filter).", -1, module_methods,
};

PyMODINIT_FUNC PyInit__cfilter(void)
{
    PyObject *m, *constants;
    if (PyType_Ready(&CoreType) < 0)
        return NULL;
    m = PyModule_Create(&module);
    if (m == NULL)
        return NULL;
    if (PyModule_AddObjectRef(m, "Core", (PyObject *)&CoreType) < 0 ||
        PyModule_AddIntConstant(m, "CORE_VERSION", CORE_VERSION) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    /* the constants as compiled, which atls.filter compares with atls.pathfilter's at import */
    constants = Py_BuildValue("{s:d,s:d,s:d,s:d,s:d,s:d,s:d}", "ACCEL_CAP", ACCEL_CAP, "ACCEL_LIMIT", ACCEL_LIMIT,
                              "U_TINY", U_TINY, "ZERO_MARGIN", ZERO_MARGIN, "V_LIMIT", V_LIMIT, "VEL_RTOL",
                              VEL_RTOL, "FAR", FAR);
    if (constants == NULL || PyModule_AddObject(m, "CONSTANTS", constants) < 0) {
        Py_XDECREF(constants);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
