/*
 * The ATLS filter's core in C: eqs. (17)-(31) of Gerelli & Guarino Lo Bianco,
 * IEEE TIE 56(10), 2009.  Operation for operation the same arithmetic as
 * atls.filter.PyCore and atls.filter.control_law (the reference, documented
 * there, degenerate cases included); the tests check identical bits.  It
 * exists for speed: one filter cycle costs about a third of the Python one.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

static const double ACCEL_CAP = 1e9;
static const double ZERO_MARGIN = 1e-9;
static const double U_TINY = 1e-100;
static const double FAR = 1e100;

/* eqs. (18)-(30) for u_min < 0 < u_max; see atls.filter.control_law */
static double control_law(double y, double ydot, double rdot, double u_min, double u_max,
                          double v_min, double v_max, double T)
{
    double z_plus, z_minus, c, s, alpha, beta, z, gamma, abs_gamma, m, half_m1, zt, w, zdot, sigma;
    int right;

    if (y > FAR || y < -FAR) {
        double v = y > 0.0 ? v_min : v_max;
        double u = (v - (ydot + rdot)) / T;
        return u < u_min ? u_min : (u > u_max ? u_max : u);
    }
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
    double T, x, xdot, r, rdot;
    int have_ref;
    double l0, l1, l2, l3;
    PyTypeObject *sample_type;
} Core;

static void core_reset_state(Core *self, double x0, double xdot0)
{
    self->x = x0;
    self->xdot = xdot0;
    self->r = x0;
    self->rdot = 0.0;
    self->have_ref = 0;
    self->l0 = 0.0;
    self->l1 = 0.0;
    self->l2 = -INFINITY;
    self->l3 = INFINITY;
}

static int Core_init(Core *self, PyObject *args, PyObject *kwds)
{
    double T, x0, xdot0;
    PyObject *sample_type;
    if (!PyArg_ParseTuple(args, "dddO", &T, &x0, &xdot0, &sample_type))
        return -1;
    if (!PyType_Check(sample_type) || !PyType_IsSubtype((PyTypeObject *)sample_type, &PyTuple_Type)) {
        PyErr_SetString(PyExc_TypeError, "sample_type must be a tuple subclass");
        return -1;
    }
    self->T = T;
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

static int as_double(PyObject *o, double *out)
{
    *out = PyFloat_AsDouble(o);
    return !(*out == -1.0 && PyErr_Occurred());
}

static PyObject *Core_step(Core *self, PyObject *const *args, Py_ssize_t nargs)
{
    double T = self->T, x = self->x, xdot = self->xdot, r, rdot, b0, b1, b2, b3;
    double u_min, u_max, v_min, v_max, u;
    int infeasible = 0;
    PyObject *bounds, *sample;

    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "step(r, rdot, bounds) takes 3 arguments");
        return NULL;
    }
    if (!as_double(args[0], &r) || !as_double(args[1], &rdot))
        return NULL;
    bounds = args[2];
    if (PyTuple_Check(bounds) && PyTuple_GET_SIZE(bounds) == 4) {
        if (!as_double(PyTuple_GET_ITEM(bounds, 0), &b0) || !as_double(PyTuple_GET_ITEM(bounds, 1), &b1) ||
            !as_double(PyTuple_GET_ITEM(bounds, 2), &b2) || !as_double(PyTuple_GET_ITEM(bounds, 3), &b3))
            return NULL;
    } else {
        PyObject *t = PySequence_Tuple(bounds);
        int ok;
        if (t == NULL)
            return NULL;
        if (PyTuple_GET_SIZE(t) != 4) {
            Py_DECREF(t);
            PyErr_SetString(PyExc_TypeError, "bounds must hold 4 values (u_min, u_max, v_min, v_max)");
            return NULL;
        }
        ok = as_double(PyTuple_GET_ITEM(t, 0), &b0) && as_double(PyTuple_GET_ITEM(t, 1), &b1) &&
             as_double(PyTuple_GET_ITEM(t, 2), &b2) && as_double(PyTuple_GET_ITEM(t, 3), &b3);
        Py_DECREF(t);
        if (!ok)
            return NULL;
    }

    /* non-finite reference: extrapolate the last finite one */
    if (-INFINITY < r && r < INFINITY && -INFINITY < rdot && rdot < INFINITY) {
        self->have_ref = 1;
    } else if (self->have_ref) {
        r = self->r + T * self->rdot;
        rdot = self->rdot;
    } else {
        r = x;
        rdot = 0.0;
    }
    self->r = r;
    self->rdot = rdot;

    if (b0 == b0) self->l0 = b0;
    if (b1 == b1) self->l1 = b1;
    if (-INFINITY <= b2 && b2 < INFINITY) self->l2 = b2;
    if (-INFINITY < b3 && b3 <= INFINITY) self->l3 = b3;
    u_min = self->l0;
    u_max = self->l1;
    v_min = self->l2;
    v_max = self->l3;
    if (u_min < -ACCEL_CAP) u_min = -ACCEL_CAP;
    else if (u_min > ACCEL_CAP) u_min = ACCEL_CAP;
    if (u_max > ACCEL_CAP) u_max = ACCEL_CAP;
    else if (u_max < -ACCEL_CAP) u_max = -ACCEL_CAP;
    if (v_max < v_min) v_max = v_min;

    /* eq. (31) */
    if (rdot > v_max) rdot = v_max;
    else if (rdot < v_min) rdot = v_min;

    if (u_min < -U_TINY && u_max > U_TINY) {
        u = control_law(x - r, xdot - rdot, rdot, u_min, u_max, v_min, v_max, T);
    } else if (u_min <= u_max) {
        double a = fabs(u_min), b = fabs(u_max);
        double margin = ZERO_MARGIN * (a > b ? a : b);
        double lo, hi;
        if (margin < ZERO_MARGIN) margin = ZERO_MARGIN;
        lo = u_min < -margin ? u_min : -margin;
        hi = u_max > margin ? u_max : margin;
        u = control_law(x - r, xdot - rdot, rdot, lo, hi, v_min, v_max, T);
        u = u < u_min ? u_min : (u > u_max ? u_max : u);
    } else {
        double lo = (v_min - xdot) / T, hi = (v_max - xdot) / T;
        infeasible = 1;
        u = 0.5 * (u_min + u_max);
        u = u < lo ? lo : (u > hi ? hi : u);
    }

    self->x = x + T * xdot + 0.5 * T * T * u; /* eq. (17) */
    self->xdot = xdot + T * u;

    sample = self->sample_type->tp_alloc(self->sample_type, 4);
    if (sample == NULL)
        return NULL;
    PyTuple_SET_ITEM(sample, 0, PyFloat_FromDouble(x));
    PyTuple_SET_ITEM(sample, 1, PyFloat_FromDouble(xdot));
    PyTuple_SET_ITEM(sample, 2, PyFloat_FromDouble(u));
    PyTuple_SET_ITEM(sample, 3, Py_NewRef(infeasible ? Py_True : Py_False));
    return sample;
}

static PyObject *Core_get_x(Core *self, void *closure) { return PyFloat_FromDouble(self->x); }
static PyObject *Core_get_xdot(Core *self, void *closure) { return PyFloat_FromDouble(self->xdot); }
static PyObject *Core_get_T(Core *self, void *closure) { return PyFloat_FromDouble(self->T); }

static PyGetSetDef Core_getset[] = {
    {"x", (getter)Core_get_x, NULL, "x_k", NULL},
    {"xdot", (getter)Core_get_xdot, NULL, "xdot_k", NULL},
    {"T", (getter)Core_get_T, NULL, "sampling time", NULL},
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
    .tp_doc = "Core(T, x0, xdot0, sample_type): the ATLS filter's state and step, eqs. (17)-(31)",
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
    PyObject *m;
    if (PyType_Ready(&CoreType) < 0)
        return NULL;
    m = PyModule_Create(&module);
    if (m == NULL)
        return NULL;
    if (PyModule_AddObjectRef(m, "Core", (PyObject *)&CoreType) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
