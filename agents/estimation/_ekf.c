/* The EKF's Joseph-form range update on C doubles: ``agents.estimation.filters.ekf_range_update_split``
 * compiled, the same bits at about a tenth of its cost.
 *
 * Each fused 2-term dot product is one C99 ``fma`` (correctly rounded, as the split-and-fsum emulation
 * in Python is); every other operation is a single IEEE-754 double operation in the Python code's order.
 * The file must be compiled without floating-point contraction (``-ffp-contract=off``, set in setup.py):
 * a compiler that fused ``x0 + k0 * y`` on its own would change the bits.
 *
 * ``range_update`` returns None wherever the Python split version hands the update to the exact
 * definition (an operand of an FMA outside 1e-140 < |v| < 1e150, a zero norm, a value that is not
 * finite): the caller then runs the Python code, so the two paths agree on every input.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

static PyObject *py_hypot = NULL; /* math.hypot: h(x) is the channel's distance, Python's hypot */

static const double LO = 1e-140, HI = 1e150;

static int in_split_range(double v) { /* lo < |v| < hi, as the Python guard tests it */
    return (LO < v && v < HI) || (-HI < v && v < -LO);
}

/* The n floats of a tuple of exactly n entries into out; -1 with an exception set otherwise. */
static int read_doubles(PyObject *tuple, double *out, Py_ssize_t n) {
    if (!PyTuple_CheckExact(tuple) || PyTuple_GET_SIZE(tuple) != n) {
        PyErr_Format(PyExc_TypeError, "expected a tuple of %zd floats", n);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(PyTuple_GET_ITEM(tuple, i));
        if (out[i] == -1.0 && PyErr_Occurred()) return -1;
    }
    return 0;
}

/* Python's math.hypot(d0, d1) as a double; -1.0 with an exception set on failure. */
static double python_hypot(double d0, double d1) {
    PyObject *args[2];
    args[0] = PyFloat_FromDouble(d0);
    if (args[0] == NULL) return -1.0;
    args[1] = PyFloat_FromDouble(d1);
    if (args[1] == NULL) {
        Py_DECREF(args[0]);
        return -1.0;
    }
    PyObject *result = PyObject_Vectorcall(py_hypot, args, 2, NULL);
    Py_DECREF(args[0]);
    Py_DECREF(args[1]);
    if (result == NULL) return -1.0;
    double value = PyFloat_AsDouble(result);
    Py_DECREF(result);
    return value;
}

PyDoc_STRVAR(range_update_doc,
"range_update(x, p, z_m, beacon, variance_m2) -> ((x0, x1), (p00, p01, p10, p11)) | None\n\n"
"ekf_range_update_split compiled: None where that function hands over to ekf_range_update.");

static PyObject *range_update(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError, "range_update takes 5 arguments");
        return NULL;
    }
    double x[2], p[4], b[2];
    if (read_doubles(args[0], x, 2) < 0 || read_doubles(args[1], p, 4) < 0 || read_doubles(args[3], b, 2) < 0)
        return NULL;
    double z = PyFloat_AsDouble(args[2]);
    if (z == -1.0 && PyErr_Occurred()) return NULL;
    double var = PyFloat_AsDouble(args[4]);
    if (var == -1.0 && PyErr_Occurred()) return NULL;

    const double x0 = x[0], x1 = x[1], p00 = p[0], p01 = p[1], p10 = p[2], p11 = p[3];
    const double d0 = x0 - b[0], d1 = x1 - b[1];
    const double norm = hypot(d0, d1); /* numpy's hypot: the C library's */
    if (!(norm > 0.0)) Py_RETURN_NONE;
    const double h0 = d0 / norm, h1 = d1 / norm;
    if (!(in_split_range(p00) && in_split_range(p10) && in_split_range(p11) && in_split_range(h0) &&
          in_split_range(h1)))
        Py_RETURN_NONE;
    /* P·Hᵀ (gemv): a_i = fma(p_i0, h0, p_i1·h1) */
    const double a0 = fma(p00, h0, p01 * h1);
    const double a1 = fma(p10, h0, p11 * h1);
    if (!in_split_range(a1)) Py_RETURN_NONE;
    /* S = fma(h1, a1, h0·a0) + R */
    const double s_inv = 1.0 / (fma(h1, a1, h0 * a0) + var);
    const double k0 = a0 * s_inv, k1 = a1 * s_inv;
    const double distance = python_hypot(d0, d1);
    if (distance == -1.0 && PyErr_Occurred()) return NULL;
    const double y = z - distance;
    const double i00 = 1.0 - k0 * h0, i01 = 0.0 - k0 * h1, i10 = 0.0 - k1 * h0, i11 = 1.0 - k1 * h1;
    if (!(in_split_range(i01) && in_split_range(i11))) Py_RETURN_NONE;
    /* (I − K·H)·P (gemm): c_ij = fma(i_i1, p_1j, i_i0·p_0j) */
    const double c00 = fma(i01, p10, i00 * p00);
    const double c01 = fma(i01, p11, i00 * p01);
    const double c10 = fma(i11, p10, i10 * p00);
    const double c11 = fma(i11, p11, i10 * p01);
    if (!(in_split_range(c01) && in_split_range(c11))) Py_RETURN_NONE;
    const double r0 = k0 * var, r1 = k1 * var;
    /* (I − K·H)·P·(I − K·H)ᵀ (gemm): b_ij = fma(c_i1, i_j1, c_i0·i_j0); + K·R·Kᵀ */
    const double q00 = fma(c01, i01, c00 * i00) + r0 * k0;
    const double q01 = fma(c01, i11, c00 * i10) + r0 * k1;
    const double q10 = fma(c11, i01, c10 * i00) + r1 * k0;
    const double q11 = fma(c11, i11, c10 * i10) + r1 * k1;
    const double y0 = x0 + k0 * y, y1 = x1 + k1 * y;
    if (!(isfinite(a0) && isfinite(s_inv) && isfinite(y) && isfinite(c00) && isfinite(c10) && isfinite(q00) &&
          isfinite(q01) && isfinite(q10) && isfinite(q11) && isfinite(y0) && isfinite(y1)))
        Py_RETURN_NONE; /* the Python code's own rules for what is not finite */
    return Py_BuildValue("((dd)(dddd))", y0, y1, q00, q01, q10, q11);
}

static PyMethodDef methods[] = {
    {"range_update", (PyCFunction)(void (*)(void))range_update, METH_FASTCALL, range_update_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module_def = {
    PyModuleDef_HEAD_INIT, "_ekf",
    "The EKF's range update compiled (see agents.estimation.filters.ekf_range_update_split).", -1, methods,
};

PyMODINIT_FUNC PyInit__ekf(void) {
    PyObject *math = PyImport_ImportModule("math");
    if (math == NULL) return NULL;
    py_hypot = PyObject_GetAttrString(math, "hypot");
    Py_DECREF(math);
    if (py_hypot == NULL) return NULL;
    return PyModule_Create(&module_def);
}
