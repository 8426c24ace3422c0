/*
 * atls._cplant: the plant's substep loop in C (atls.plant.Plant.run_compiled).
 *
 * Per control sample: the controller (a Python callable, called first, with no
 * argument), then `substeps` MuJoCo physics steps, each followed by the
 * velocity saturation (7) of the paper (a saturated integrator: every joint
 * velocity clipped into [qdot_min_j, qdot_max_j]); the steps after which some
 * joint was clipped by more than its tolerance are counted, and the largest
 * amount clipped is kept.  Comparison for comparison and assignment for
 * assignment the Python loop of atls.plant.Plant.run (the reference; the tests
 * compare every logged value of every experiment bit for bit).
 *
 * No MuJoCo header is compiled in and no struct layout is assumed, so that a
 * build cannot silently run against another MuJoCo than the one it was built
 * beside:
 *   - mj_step, mj_version and the legacy error hook mju_user_error are
 *     resolved at run time (dlopen with RTLD_NOLOAD, then dlsym) from the
 *     libmujoco that the imported `mujoco` module has already loaded; bind()
 *     refuses a library whose mj_version() is not the one the caller passes
 *     (mujoco.mj_version()), or that lacks one of the three symbols;
 *   - the model and the data are the addresses MjModel._address and
 *     MjData._address give; the Stepper keeps both Python objects alive;
 *   - the joint velocities are written through the buffer of the numpy view
 *     data.qvel (float64, C-contiguous), held for the Stepper's lifetime.
 * What is assumed of MuJoCo: `void mj_step(const mjModel*, mjData*)`,
 * `int mj_version(void)` and `void (*mju_user_error)(const char*)`.
 *
 * Errors.  mju_error inside mj_step must not reach MuJoCo's default handler
 * (it prints and exits the process).  While a period runs, this module's
 * handler is in mju_user_error: on the thread running the period it records
 * the message and siglongjmps back (MuJoCo documents that an error handler
 * must not return; a jump out is the intended use), and the period raises
 * RuntimeError; on any other thread it hands the message to the handler that
 * was there before.  The period is then abandoned: the MjData must be reset
 * before it is stepped again (the run that owns it has failed anyway).
 *
 * The GIL is held throughout (Python callbacks of MuJoCo, if any are
 * installed, run as they would under mujoco.mj_step); signals are checked once
 * per period, so Ctrl-C interrupts a loop without controller too.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <dlfcn.h>
#include <setjmp.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define LOOP_VERSION 1 /* atls.plant checks it: a stale build is not used */

typedef void (*mj_step_fn)(const void *m, void *d);
typedef int (*mj_version_fn)(void);
typedef void (*mj_error_fn)(const char *msg);

static mj_step_fn g_step = NULL;
static mj_error_fn *g_user_error = NULL; /* the address of mju_user_error in libmujoco */
static mj_error_fn g_previous = NULL;    /* what was in it when the running period began */

static _Thread_local sigjmp_buf *t_jump = NULL;
static _Thread_local char t_message[1024];

static void on_mj_error(const char *msg)
{
    sigjmp_buf *jump = t_jump;
    if (jump != NULL) {
        t_jump = NULL;
        snprintf(t_message, sizeof t_message, "%s", msg != NULL ? msg : "(no message)");
        siglongjmp(*jump, 1);
    }
    if (g_previous != NULL && g_previous != on_mj_error)
        g_previous(msg); /* another thread's error: what would have handled it */
    fprintf(stderr, "ERROR: %s\n", msg != NULL ? msg : "");
    exit(EXIT_FAILURE); /* what MuJoCo's default handler does */
}

/* bind(libpath, expected_version) -> int */
static PyObject *cplant_bind(PyObject *self, PyObject *args)
{
    const char *path;
    int expected, v;
    void *lib;
    mj_step_fn step;
    mj_version_fn version;
    mj_error_fn *user_error;

    if (!PyArg_ParseTuple(args, "si", &path, &expected))
        return NULL;
    lib = dlopen(path, RTLD_NOW | RTLD_NOLOAD);
    if (lib == NULL) {
        PyErr_Format(PyExc_ImportError, "%s is not loaded in this process", path);
        return NULL;
    }
    /* the handle is kept: the library stays loaded as long as the mujoco module anyway */
    step = (mj_step_fn)dlsym(lib, "mj_step");
    version = (mj_version_fn)dlsym(lib, "mj_version");
    user_error = (mj_error_fn *)dlsym(lib, "mju_user_error");
    if (step == NULL || version == NULL || user_error == NULL) {
        PyErr_Format(PyExc_ImportError, "%s lacks mj_step, mj_version or mju_user_error", path);
        return NULL;
    }
    v = version();
    if (v != expected) {
        PyErr_Format(PyExc_ImportError, "%s is MuJoCo %d, the mujoco module reports %d", path, v, expected);
        return NULL;
    }
    g_step = step;
    g_user_error = user_error;
    return PyLong_FromLong(v);
}

typedef struct {
    PyObject_HEAD
    PyObject *model; /* the MjModel and MjData, alive while their addresses are used */
    PyObject *data;
    const void *m;
    void *d;
    Py_buffer qvel; /* the view data.qvel */
    int have_qvel;
    Py_ssize_t n;   /* joints saturated: qvel[0:n] */
    double *bounds; /* lo[n], hi[n], tol[n] */
    int saturate;
    int busy;
    double worst; /* the largest amount clipped so far */
} Stepper;

static void Stepper_dealloc(Stepper *s)
{
    if (s->have_qvel)
        PyBuffer_Release(&s->qvel);
    Py_XDECREF(s->model);
    Py_XDECREF(s->data);
    PyMem_Free(s->bounds);
    Py_TYPE(s)->tp_free((PyObject *)s);
}

static void *address_of(PyObject *obj, const char *what)
{
    PyObject *a = PyObject_GetAttrString(obj, "_address");
    void *p;
    if (a == NULL)
        return NULL;
    p = PyLong_AsVoidPtr(a);
    Py_DECREF(a);
    if (p == NULL && !PyErr_Occurred())
        PyErr_Format(PyExc_ValueError, "the %s has a null address", what);
    return p;
}

static int read_doubles(PyObject *seq, double *out, Py_ssize_t n, const char *name)
{
    PyObject *fast = PySequence_Fast(seq, name);
    Py_ssize_t i;
    if (fast == NULL)
        return -1;
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        PyErr_Format(PyExc_ValueError, "%s must have %zd entries", name, n);
        Py_DECREF(fast);
        return -1;
    }
    for (i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, i));
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

static int is_float64(const Py_buffer *b)
{
    return b->itemsize == 8 && b->format != NULL && (strcmp(b->format, "d") == 0 || strcmp(b->format, "=d") == 0 ||
                                                      strcmp(b->format, "@d") == 0);
}

/* Stepper(model, data, qvel, qdot_min, qdot_max, tol, saturate) */
static int Stepper_init(Stepper *s, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"model", "data", "qvel", "qdot_min", "qdot_max", "tol", "saturate", NULL};
    PyObject *model, *data, *qvel, *lo, *hi, *tol;
    int saturate = 1;
    Py_ssize_t n;

    if (g_step == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "atls._cplant: call bind() first");
        return -1;
    }
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OOOOOO|p", kwlist, &model, &data, &qvel, &lo, &hi, &tol,
                                     &saturate))
        return -1;
    if (s->model != NULL || s->have_qvel || s->bounds != NULL) {
        PyErr_SetString(PyExc_RuntimeError, "a Stepper is initialised once");
        return -1;
    }
    s->m = address_of(model, "model");
    if (s->m == NULL)
        return -1;
    s->d = address_of(data, "data");
    if (s->d == NULL)
        return -1;
    n = PySequence_Size(lo);
    if (n < 0)
        return -1;
    if (PyObject_GetBuffer(qvel, &s->qvel, PyBUF_WRITABLE | PyBUF_FORMAT | PyBUF_C_CONTIGUOUS) < 0)
        return -1;
    s->have_qvel = 1;
    if (!is_float64(&s->qvel) || s->qvel.len < n * (Py_ssize_t)sizeof(double) ||
        (uintptr_t)s->qvel.buf % _Alignof(double) != 0) {
        PyErr_SetString(PyExc_TypeError, "qvel must be an aligned, contiguous float64 array with an entry per bound");
        return -1;
    }
    s->bounds = PyMem_Calloc(3 * (size_t)(n > 0 ? n : 1), sizeof(double));
    if (s->bounds == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    if (read_doubles(lo, s->bounds, n, "qdot_min") < 0 || read_doubles(hi, s->bounds + n, n, "qdot_max") < 0 ||
        read_doubles(tol, s->bounds + 2 * n, n, "tol") < 0)
        return -1;
    s->n = n;
    s->saturate = saturate;
    s->worst = 0.0;
    s->model = Py_NewRef(model);
    s->data = Py_NewRef(data);
    return 0;
}

/* `substeps` steps, each followed by the saturation (7); the number of steps after which a joint
   was clipped by more than its tol, or -1 when MuJoCo raised an error (its text in t_message) */
static long period(Stepper *s, long substeps)
{
    const void *m = s->m;
    void *d = s->d;
    double *qvel = (double *)s->qvel.buf;
    const Py_ssize_t n = s->n;
    const double *lo = s->bounds, *hi = s->bounds + n, *tol = s->bounds + 2 * n;
    const int saturate = s->saturate;
    long i = 0, count = 0; /* not read after a longjmp: worst is */
    volatile double worst = s->worst;
    sigjmp_buf jump;

    g_previous = *g_user_error;
    *g_user_error = on_mj_error;
    if (sigsetjmp(jump, 0) != 0) {
        *g_user_error = g_previous;
        s->worst = worst;
        return -1;
    }
    t_jump = &jump;
    for (i = 0; i < substeps; i++) {
        g_step(m, d);
        if (saturate) {
            int hit = 0;
            Py_ssize_t j;
            for (j = 0; j < n; j++) {
                double v = qvel[j], over;
                if (v > hi[j]) {
                    qvel[j] = hi[j];
                    over = v - hi[j];
                } else if (v < lo[j]) {
                    qvel[j] = lo[j];
                    over = lo[j] - v;
                } else {
                    continue;
                }
                if (over > worst)
                    worst = over;
                if (over > tol[j])
                    hit = 1;
            }
            count += hit;
        }
    }
    t_jump = NULL;
    *g_user_error = g_previous;
    s->worst = worst;
    return count;
}

/* one period with the checks around it; -1 with a Python error set */
static long checked_period(Stepper *s, long substeps)
{
    long count;
    if (s->busy) {
        PyErr_SetString(PyExc_RuntimeError, "the Stepper is already stepping (re-entered from a callback)");
        return -1;
    }
    if (PyErr_CheckSignals() < 0)
        return -1;
    s->busy = 1;
    count = period(s, substeps);
    s->busy = 0;
    if (count < 0)
        PyErr_Format(PyExc_RuntimeError, "MuJoCo error in mj_step: %s", t_message);
    return count;
}

static PyObject *Stepper_period(Stepper *s, PyObject *arg)
{
    long substeps = PyLong_AsLong(arg), count;
    if (substeps == -1 && PyErr_Occurred())
        return NULL;
    if (substeps < 0) {
        PyErr_SetString(PyExc_ValueError, "substeps must be >= 0");
        return NULL;
    }
    count = checked_period(s, substeps);
    return count < 0 ? NULL : PyLong_FromLong(count);
}

static int int32_array(Py_buffer *b, Py_ssize_t n)
{
    const char *f = b->format;
    if (f != NULL && (f[0] == '@' || f[0] == '='))
        f++;
    return b->itemsize == 4 && f != NULL && strcmp(f, "i") == 0 && b->len >= n * 4;
}

/* run(control, n_samples, substeps, clipped) */
static PyObject *Stepper_run(Stepper *s, PyObject *args)
{
    PyObject *control;
    PyObject *clipped;
    Py_ssize_t n_samples, k;
    long substeps;
    Py_buffer out;
    int32_t *c;

    if (!PyArg_ParseTuple(args, "OnlO", &control, &n_samples, &substeps, &clipped))
        return NULL;
    if (substeps < 0 || n_samples < 0 || substeps > INT32_MAX) {
        PyErr_SetString(PyExc_ValueError, "n_samples and substeps must be >= 0");
        return NULL;
    }
    if (control != Py_None && !PyCallable_Check(control)) {
        PyErr_SetString(PyExc_TypeError, "control must be callable or None");
        return NULL;
    }
    if (PyObject_GetBuffer(clipped, &out, PyBUF_WRITABLE | PyBUF_FORMAT | PyBUF_C_CONTIGUOUS) < 0)
        return NULL;
    if (!int32_array(&out, n_samples)) {
        PyBuffer_Release(&out);
        PyErr_SetString(PyExc_TypeError, "clipped must be a contiguous int32 array of n_samples entries");
        return NULL;
    }
    c = (int32_t *)out.buf;
    for (k = 0; k < n_samples; k++) {
        long count;
        if (control != Py_None) {
            PyObject *r = PyObject_CallNoArgs(control);
            if (r == NULL)
                goto fail;
            Py_DECREF(r);
        }
        count = checked_period(s, substeps);
        if (count < 0)
            goto fail;
        c[k] = (int32_t)count;
    }
    PyBuffer_Release(&out);
    Py_RETURN_NONE;
fail:
    PyBuffer_Release(&out);
    return NULL;
}

static PyObject *Stepper_get_worst(Stepper *s, void *closure) { return PyFloat_FromDouble(s->worst); }

static PyMethodDef Stepper_methods[] = {
    {"period", (PyCFunction)Stepper_period, METH_O,
     "period(substeps) -> int: substeps physics steps, each followed by the saturation (7); the number of "
     "steps after which a joint was clipped by more than its tol."},
    {"run", (PyCFunction)Stepper_run, METH_VARARGS,
     "run(control, n_samples, substeps, clipped): for each sample k, control() (None: no call), then "
     "clipped[k] = period(substeps); clipped is an int32 array."},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef Stepper_getset[] = {
    {"worst", (getter)Stepper_get_worst, NULL, "the largest amount clipped so far", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject StepperType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "atls._cplant.Stepper",
    .tp_basicsize = sizeof(Stepper),
    .tp_dealloc = (destructor)Stepper_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Stepper(model, data, qvel, qdot_min, qdot_max, tol, saturate=True): the substep loop of one "
              "MjModel/MjData with the velocity saturation (7).",
    .tp_methods = Stepper_methods,
    .tp_getset = Stepper_getset,
    .tp_init = (initproc)Stepper_init,
    .tp_new = PyType_GenericNew,
};

static PyMethodDef module_methods[] = {
    {"bind", cplant_bind, METH_VARARGS,
     "bind(libpath, expected_version) -> int: resolve mj_step from the libmujoco already loaded from libpath, "
     "checking that its mj_version() is expected_version."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "atls._cplant", "The plant's substep loop with the velocity saturation (7), in C.", -1,
    module_methods,
};

PyMODINIT_FUNC PyInit__cplant(void)
{
    PyObject *mod;
    if (PyType_Ready(&StepperType) < 0)
        return NULL;
    mod = PyModule_Create(&module);
    if (mod == NULL)
        return NULL;
    if (PyModule_AddIntConstant(mod, "LOOP_VERSION", LOOP_VERSION) < 0 ||
        PyModule_AddObjectRef(mod, "Stepper", (PyObject *)&StepperType) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
