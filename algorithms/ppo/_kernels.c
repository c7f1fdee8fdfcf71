/* The step of `ppo` in C: the one-pass odd actor and the sway guard's test and search.
 *
 * PPOCueing.step spent most of its time in interpreter and NumPy per-call overhead: three
 * products and two tanh on vectors of 32-64 values, each call costing 1-2 us of dispatch
 * for well under a microsecond of arithmetic, and more when a board's channel has left the
 * caches cold; then the guard's test, a few Python calls.  This extension does each in one
 * call.
 *
 *     actor = TanhActor(w0, w1, w2)        # float64 C-contiguous, (n_in, h1) (h1, h2) (h2, 2)
 *     mean_a, mean_w = actor.mean(head, src, idx)
 *
 * The observation is `head` (a tuple of floats) followed by src.flat[idx] (src a 1-D or
 * 2-D float64 array of any strides, idx a 1-D int64 array; both None when there is no
 * tail).  The weights are copied at construction.  The arithmetic is NumPy's up to the
 * order of the sums and tanh's last bits (outputs agree to ~1e-14).
 *
 *     actor = TanhActor(w0, w1, w2, err_a=A, err_b=B)   # (n, n) and (n, 2)
 *     actor.error_step(e_f, e_omega); actor.error_reset()
 *
 * gives the actor a linear filter x <- A x + B e of its own (the vestibular error state of
 * MDPConfig.error_state), whose n states follow the head in the observation.
 *
 *     sway_can_stop(y, v, a, da, y_limit, da_max, dt) -> bool
 *
 * is SwayGuard's test (guard.py) of whether `da` leaves a state that can still stop inside,
 * operation for operation, so that it decides exactly as the Python does (built with
 * -ffp-contract=off: no fused multiply-adds), and
 *
 *     sway_largest_safe(y, v, a, da, y_limit, da_max, dt) -> float
 *
 * its search, when the test fails, for the largest change that can still stop below
 * +y_limit: the same bisection over the same grid, to the last bit (twelve Python calls of
 * the peak and the integrator each, 30-40 us a step, where the guard acts).
 * tests/algorithms/test_ppo_kernels.py checks all three against the Python and NumPy code.
 *
 * Built by setuptools as an optional extension: where no compiler is at hand, PPOCueing
 * runs the same step in Python and NumPy (cueing.py), and its results record which ran.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

typedef struct {
    PyObject_HEAD
    Py_ssize_t n_in, n_h1, n_h2;
    double *w0; /* n_in x n_h1, row-major */
    double *w1; /* n_h1 x n_h2 */
    double *w2; /* n_h2 x 2 */
    double *x, *h1, *h2; /* work vectors */
    Py_ssize_t n_err;     /* states of the error filter (0: none), after the head */
    double *err_a;        /* n_err x n_err */
    double *err_b;        /* n_err x 2 */
    double *err_x;        /* its state, then n_err of work space */
} TanhActor;

static void
TanhActor_dealloc(TanhActor *self)
{
    PyMem_Free(self->w0);
    PyMem_Free(self->w1);
    PyMem_Free(self->w2);
    PyMem_Free(self->x);
    PyMem_Free(self->err_a);
    PyMem_Free(self->err_b);
    PyMem_Free(self->err_x);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* A copy of a float64 C-contiguous 2-D buffer of shape (rows, cols); rows/cols -1: any. */
static double *
copy_matrix(PyObject *obj, const char *name, Py_ssize_t rows, Py_ssize_t cols,
            Py_ssize_t *rows_out, Py_ssize_t *cols_out)
{
    Py_buffer view;
    if (PyObject_GetBuffer(obj, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        return NULL;
    double *copy = NULL;
    if (view.ndim != 2 || view.format == NULL || strcmp(view.format, "d") != 0) {
        PyErr_Format(PyExc_ValueError, "%s must be a 2-D float64 array", name);
    }
    else if ((rows >= 0 && view.shape[0] != rows) || (cols >= 0 && view.shape[1] != cols)) {
        PyErr_Format(PyExc_ValueError, "%s has shape (%zd, %zd), expected (%zd, %zd)", name,
                     view.shape[0], view.shape[1], rows, cols);
    }
    else if (view.shape[0] == 0 || view.shape[1] == 0) {
        PyErr_Format(PyExc_ValueError, "%s is empty", name);
    }
    else {
        copy = PyMem_Malloc((size_t)view.len);
        if (copy == NULL)
            PyErr_NoMemory();
        else {
            memcpy(copy, view.buf, (size_t)view.len);
            *rows_out = view.shape[0];
            *cols_out = view.shape[1];
        }
    }
    PyBuffer_Release(&view);
    return copy;
}

static int
TanhActor_init(TanhActor *self, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"w0", "w1", "w2", "err_a", "err_b", NULL};
    PyObject *o0, *o1, *o2, *oa = Py_None, *ob = Py_None;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OOO|OO", kwlist, &o0, &o1, &o2, &oa, &ob))
        return -1;
    if (self->w0 != NULL) {
        PyErr_SetString(PyExc_RuntimeError, "TanhActor is initialised once");
        return -1;
    }
    Py_ssize_t r, c, h1, h2;
    self->w0 = copy_matrix(o0, "w0", -1, -1, &self->n_in, &h1);
    if (self->w0 == NULL)
        return -1;
    self->w1 = copy_matrix(o1, "w1", h1, -1, &r, &h2);
    if (self->w1 == NULL)
        return -1;
    self->w2 = copy_matrix(o2, "w2", h2, 2, &r, &c);
    if (self->w2 == NULL)
        return -1;
    self->n_h1 = h1;
    self->n_h2 = h2;
    self->x = PyMem_Malloc(sizeof(double) * (size_t)(self->n_in + h1 + h2));
    if (self->x == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    self->h1 = self->x + self->n_in;
    self->h2 = self->h1 + h1;
    if ((oa == Py_None) != (ob == Py_None)) {
        PyErr_SetString(PyExc_ValueError, "give both err_a and err_b, or neither");
        return -1;
    }
    if (oa != Py_None) {
        Py_ssize_t n;
        self->err_a = copy_matrix(oa, "err_a", -1, -1, &n, &c);
        if (self->err_a == NULL)
            return -1;
        if (c != n || n >= self->n_in) {
            PyErr_Format(PyExc_ValueError, "err_a must be square with fewer states than the "
                         "actor's %zd inputs, got (%zd, %zd)", self->n_in, n, c);
            return -1;
        }
        self->err_b = copy_matrix(ob, "err_b", n, 2, &r, &c);
        if (self->err_b == NULL)
            return -1;
        self->err_x = PyMem_Calloc((size_t)(2 * n), sizeof(double));
        if (self->err_x == NULL) {
            PyErr_NoMemory();
            return -1;
        }
        self->n_err = n;
    }
    return 0;
}

/* tanh from one exp: libm's tanh takes ~30 ns here and exp ~11 ns, and the hidden layers
 * need 128 a step.  The absolute error is below 4e-16 (exp's half ulp, halved, plus the
 * rounding of the subtraction); exp overflows to inf for large |x|, which gives 1. */
static inline double
tanh_exp(double x)
{
    const double t = 1.0 - 2.0 / (exp(2.0 * fabs(x)) + 1.0);
    return copysign(t, x);
}

/* y = tanh(x W) for x of n, W n x m row-major: the sums run over x in order. */
static void
tanh_layer(const double *x, const double *w, Py_ssize_t n, Py_ssize_t m, double *y)
{
    for (Py_ssize_t j = 0; j < m; j++)
        y[j] = 0.0;
    for (Py_ssize_t i = 0; i < n; i++) {
        const double xi = x[i];
        const double *row = w + i * m;
        for (Py_ssize_t j = 0; j < m; j++)
            y[j] += xi * row[j];
    }
    for (Py_ssize_t j = 0; j < m; j++)
        y[j] = tanh_exp(y[j]);
}

/* Gather src.flat[idx] into out; -1 with an exception set on a bad argument. */
static int
gather_tail(PyObject *src, PyObject *idx, Py_ssize_t n_tail, double *out)
{
    if (n_tail == 0) {
        if (src == Py_None && idx == Py_None)
            return 0;
    }
    else if (src == Py_None || idx == Py_None) {
        PyErr_Format(PyExc_ValueError, "the actor takes %zd inputs after the head: give src "
                     "and idx", n_tail);
        return -1;
    }
    Py_buffer s, k;
    if (PyObject_GetBuffer(src, &s, PyBUF_STRIDES | PyBUF_FORMAT) < 0)
        return -1;
    if (PyObject_GetBuffer(idx, &k, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        PyBuffer_Release(&s);
        return -1;
    }
    int status = -1;
    if (s.ndim < 1 || s.ndim > 2 || s.format == NULL || strcmp(s.format, "d") != 0)
        PyErr_SetString(PyExc_ValueError, "src must be a 1-D or 2-D float64 array");
    else if (k.ndim != 1 || k.format == NULL || k.itemsize != 8
             || (strcmp(k.format, "l") != 0 && strcmp(k.format, "q") != 0))
        PyErr_SetString(PyExc_ValueError, "idx must be a 1-D int64 array");
    else if (k.shape[0] != n_tail)
        PyErr_Format(PyExc_ValueError, "idx has %zd entries, the actor takes %zd after the head",
                     k.shape[0], n_tail);
    else {
        const int64_t *flat = (const int64_t *)k.buf;
        const Py_ssize_t cols = s.ndim == 2 ? s.shape[1] : 1;
        const Py_ssize_t size = s.shape[0] * cols;
        const Py_ssize_t col_stride = s.ndim == 2 ? s.strides[1] : 0;
        const char *base = (const char *)s.buf;
        status = 0;
        for (Py_ssize_t i = 0; i < n_tail; i++) {
            const int64_t f = flat[i];
            if (f < 0 || f >= size) {
                PyErr_Format(PyExc_IndexError, "idx[%zd] = %lld is outside src (%zd values)",
                             i, (long long)f, size);
                status = -1;
                break;
            }
            const Py_ssize_t row = (Py_ssize_t)(f / cols), col = (Py_ssize_t)(f % cols);
            out[i] = *(const double *)(base + row * s.strides[0] + col * col_stride);
        }
    }
    PyBuffer_Release(&k);
    PyBuffer_Release(&s);
    return status;
}

static PyObject *
TanhActor_mean(TanhActor *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "mean(head, src, idx) takes 3 arguments");
        return NULL;
    }
    PyObject *head = args[0];
    if (!PyTuple_Check(head)) {
        PyErr_SetString(PyExc_TypeError, "head must be a tuple of floats");
        return NULL;
    }
    const Py_ssize_t n_head = PyTuple_GET_SIZE(head);
    if (n_head + self->n_err > self->n_in) {
        PyErr_Format(PyExc_ValueError, "head has %zd values and the error filter %zd, the "
                     "actor takes %zd inputs", n_head, self->n_err, self->n_in);
        return NULL;
    }
    double *x = self->x;
    for (Py_ssize_t i = 0; i < n_head; i++) {
        x[i] = PyFloat_AsDouble(PyTuple_GET_ITEM(head, i));
        if (x[i] == -1.0 && PyErr_Occurred())
            return NULL;
    }
    const Py_ssize_t n_front = n_head + self->n_err;
    for (Py_ssize_t i = 0; i < self->n_err; i++)
        x[n_head + i] = self->err_x[i];
    if (gather_tail(args[1], args[2], self->n_in - n_front, x + n_front) < 0)
        return NULL;
    tanh_layer(x, self->w0, self->n_in, self->n_h1, self->h1);
    tanh_layer(self->h1, self->w1, self->n_h1, self->n_h2, self->h2);
    double out0 = 0.0, out1 = 0.0;
    for (Py_ssize_t i = 0; i < self->n_h2; i++) {
        out0 += self->h2[i] * self->w2[2 * i];
        out1 += self->h2[i] * self->w2[2 * i + 1];
    }
    return Py_BuildValue("(dd)", out0, out1);
}

/* x <- A x + B (e_f, e_omega): the sums as NumPy's A.dot(x) + B.dot(e). */
static PyObject *
TanhActor_error_step(TanhActor *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "error_step(e_f, e_omega) takes 2 arguments");
        return NULL;
    }
    if (self->n_err == 0) {
        PyErr_SetString(PyExc_ValueError, "this actor has no error filter (err_a, err_b)");
        return NULL;
    }
    const double e_f = PyFloat_AsDouble(args[0]);
    if (e_f == -1.0 && PyErr_Occurred())
        return NULL;
    const double e_w = PyFloat_AsDouble(args[1]);
    if (e_w == -1.0 && PyErr_Occurred())
        return NULL;
    const Py_ssize_t n = self->n_err;
    double *x = self->err_x, *next = self->err_x + n;
    for (Py_ssize_t i = 0; i < n; i++) {
        double sum = 0.0;
        for (Py_ssize_t j = 0; j < n; j++)
            sum += self->err_a[i * n + j] * x[j];
        next[i] = sum + (self->err_b[2 * i] * e_f + self->err_b[2 * i + 1] * e_w);
    }
    memcpy(x, next, sizeof(double) * (size_t)n);
    Py_RETURN_NONE;
}

static PyObject *
TanhActor_error_reset(TanhActor *self, PyObject *Py_UNUSED(ignored))
{
    for (Py_ssize_t i = 0; i < self->n_err; i++)
        self->err_x[i] = 0.0;
    Py_RETURN_NONE;
}

static PyObject *
TanhActor_error_state(TanhActor *self, void *Py_UNUSED(closure))
{
    PyObject *t = PyTuple_New(self->n_err);
    if (t == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < self->n_err; i++) {
        PyObject *v = PyFloat_FromDouble(self->err_x[i]);
        if (v == NULL) {
            Py_DECREF(t);
            return NULL;
        }
        PyTuple_SET_ITEM(t, i, v);
    }
    return t;
}

/* SwayGuard.peak: the highest y reached from (y, v, a) braking at the full rate `d` from the
 * next step on; the same expressions in the same order as guard.py. */
static double
sway_peak(double y, double v, double a, double d, double dt)
{
    const double b = a - 0.5 * d;
    const double disc = b * b + 2.0 * d * v / dt;
    if (disc < 0.0)
        return y;
    const double root = (b + sqrt(disc)) / d;
    if (root <= 0.0)
        return y;
    double best = y;
    const double n0 = floor(root);
    for (int step = 0; step < 2; step++) {
        const double n = n0 + step;
        if (n < 1.0)
            continue;
        const double sum_v = n * v + dt * (a * n * (n - 1.0) / 2.0
                                           - d * (n - 1.0) * n * (n + 1.0) / 6.0);
        const double sum_a = n * a - d * n * (n + 1.0) / 2.0;
        const double y_n = y + dt * sum_v + 0.5 * dt * dt * sum_a;
        if (y_n > best)
            best = y_n;
    }
    return best;
}

/* SwayGuard._after: (y, v, a) one step after commanding a + da, mcabench.platform.advance's
 * expressions. */
static void
sway_after(double y, double v, double a, double da, double dt, double *y1, double *v1,
           double *a1)
{
    *a1 = a + da;
    *y1 = y + v * dt + 0.5 * *a1 * dt * dt;
    *v1 = v + *a1 * dt;
}

/* The arguments of the guard's two functions: a state, a change, the guard's settings. */
typedef struct {
    double y, v, a, da, limit, d, dt;
} SwayArgs;

/* The seven floats (y, v, a, da, y_limit, da_max, dt) into *in; -1 with an exception set
 * when they are not seven numbers. */
static int
sway_args(PyObject *const *args, Py_ssize_t nargs, const char *name, SwayArgs *in)
{
    if (nargs != 7) {
        PyErr_Format(PyExc_TypeError, "%s(y, v, a, da, y_limit, da_max, dt) takes 7 arguments",
                     name);
        return -1;
    }
    double x[7];
    for (int i = 0; i < 7; i++) {
        x[i] = PyFloat_AsDouble(args[i]);
        if (x[i] == -1.0 && PyErr_Occurred())
            return -1;
    }
    *in = (SwayArgs){x[0], x[1], x[2], x[3], x[4], x[5], x[6]};
    return 0;
}

static PyObject *
sway_can_stop(PyObject *Py_UNUSED(module), PyObject *const *args, Py_ssize_t nargs)
{
    SwayArgs in;
    if (sway_args(args, nargs, "sway_can_stop", &in) < 0)
        return NULL;
    double y1, v1, a1;
    sway_after(in.y, in.v, in.a, in.da, in.dt, &y1, &v1, &a1);
    if ((v1 > 0.0 || a1 > 0.0 ? sway_peak(y1, v1, a1, in.d, in.dt) : y1) > in.limit)
        Py_RETURN_FALSE;
    if ((v1 < 0.0 || a1 < 0.0 ? sway_peak(-y1, -v1, -a1, in.d, in.dt) : -y1) > in.limit)
        Py_RETURN_FALSE;
    Py_RETURN_TRUE;
}

/* The GRID of guard.py: the points lo + (hi - lo) j / GRID the search chooses from. */
#define SWAY_GRID 4096

static PyObject *
sway_largest_safe(PyObject *Py_UNUSED(module), PyObject *const *args, Py_ssize_t nargs)
{
    SwayArgs in;
    if (sway_args(args, nargs, "sway_largest_safe", &in) < 0)
        return NULL;
    /* SwayGuard._bisect, expression for expression: lo, hi = -d, min(da, d) */
    const double lo = -in.d, hi = (in.d < in.da) ? in.d : in.da;
    const double width = hi - lo;
    long j_lo = 0, j_hi = SWAY_GRID;
    while (j_hi - j_lo > 1) {
        const long j_mid = (j_lo + j_hi) / 2;
        const double mid = lo + width * ((double)j_mid / SWAY_GRID);
        double y1, v1, a1;
        sway_after(in.y, in.v, in.a, mid, in.dt, &y1, &v1, &a1);
        if (sway_peak(y1, v1, a1, in.d, in.dt) > in.limit)
            j_hi = j_mid;
        else
            j_lo = j_mid;
    }
    return PyFloat_FromDouble(lo + width * ((double)j_lo / SWAY_GRID));
}

static PyObject *
TanhActor_n_in(TanhActor *self, void *Py_UNUSED(closure))
{
    return PyLong_FromSsize_t(self->n_in);
}

static PyMethodDef TanhActor_methods[] = {
    {"mean", (PyCFunction)(void (*)(void))TanhActor_mean, METH_FASTCALL,
     "mean(head, src, idx) -> (float, float): the actor's output for the observation "
     "head + src.flat[idx] (with an error filter: head + its state + src.flat[idx])"},
    {"error_step", (PyCFunction)(void (*)(void))TanhActor_error_step, METH_FASTCALL,
     "error_step(e_f, e_omega): the error filter's step x <- A x + B (e_f, e_omega)"},
    {"error_reset", (PyCFunction)TanhActor_error_reset, METH_NOARGS,
     "error_reset(): the error filter back to rest"},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef TanhActor_getset[] = {
    {"n_in", (getter)TanhActor_n_in, NULL, "inputs of the observation", NULL},
    {"error_state", (getter)TanhActor_error_state, NULL, "the error filter's state", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject TanhActorType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "mcabench.algorithms.ppo._kernels.TanhActor",
    .tp_doc = PyDoc_STR("TanhActor(w0, w1, w2, err_a=None, err_b=None): a bias-free tanh MLP "
                        "with two hidden layers and two outputs, weights copied (float64, "
                        "C-contiguous), optionally with a linear error filter whose states "
                        "follow the head in the observation."),
    .tp_basicsize = sizeof(TanhActor),
    .tp_itemsize = 0,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)TanhActor_init,
    .tp_dealloc = (destructor)TanhActor_dealloc,
    .tp_methods = TanhActor_methods,
    .tp_getset = TanhActor_getset,
};

static PyMethodDef module_methods[] = {
    {"sway_can_stop", (PyCFunction)(void (*)(void))sway_can_stop, METH_FASTCALL,
     "sway_can_stop(y, v, a, da, y_limit, da_max, dt) -> bool: whether SwayGuard.filter "
     "keeps da (the platform can still stop inside after it)"},
    {"sway_largest_safe", (PyCFunction)(void (*)(void))sway_largest_safe, METH_FASTCALL,
     "sway_largest_safe(y, v, a, da, y_limit, da_max, dt) -> float: SwayGuard's search for "
     "the largest change up to da that can still stop below +y_limit"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT,
    .m_name = "mcabench.algorithms.ppo._kernels",
    .m_doc = PyDoc_STR("The step of ppo in C: the one-pass actor and the sway guard's test "
                       "and search."),
    .m_size = -1,
    .m_methods = module_methods,
};

PyMODINIT_FUNC
PyInit__kernels(void)
{
    if (PyType_Ready(&TanhActorType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL)
        return NULL;
    Py_INCREF(&TanhActorType);
    if (PyModule_AddObject(m, "TanhActor", (PyObject *)&TanhActorType) < 0) {
        Py_DECREF(&TanhActorType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
