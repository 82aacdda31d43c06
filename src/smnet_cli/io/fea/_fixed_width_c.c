/* The inner loop of fixed_width.parse in C: exact decimals of right-aligned fixed-width fields.
 *
 * Optional: setup.py builds it where a C compiler is at hand; without it the numpy path in
 * fixed_width.py gives the same numbers about five times slower. Only the plain decimals of a
 * report are read here ([+-]digits[.digits][(E|e)[+-]d{1,3}], right-aligned, nothing else in the
 * field): anything else makes the call decline, and the caller falls back to its slower readers,
 * which name the faulty line. No Python objects are made per field, and the GIL is released.
 *
 * Exactness: the digits make an integer M (exact in uint64 for <= 19 digits) and the dot and the
 * exponent a power of ten k; for M < 2**53 and |k| <= 22 both M and 10**|k| are exact doubles, so
 * M * 10**k (or M / 10**-k) is one correctly rounded IEEE operation: the fast path of
 * decimal-to-binary conversion (Clinger 1990), the value float() gives. Outside it we decline.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>

static const double P10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                               1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                               1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

/* One field [p, end): 0 and *out set, or -1 when it is not a plain decimal in the fast path. */
static int field(const unsigned char *p, const unsigned char *end, double *out) {
    while (p < end && *p == ' ') p++;
    int neg = 0;
    if (p < end && (*p == '-' || *p == '+')) neg = *p++ == '-';
    uint64_t m = 0;
    int digits = 0, frac = 0, dot = 0;
    for (; p < end; p++) {
        unsigned d = (unsigned)*p - '0';
        if (d < 10) {
            if (++digits > 19) return -1; /* past uint64: not a report's number anyway */
            m = m * 10 + d;
            frac += dot;
        } else if (*p == '.' && !dot) {
            dot = 1;
        } else {
            break;
        }
    }
    if (digits == 0) return -1;
    int k = 0;
    if (p < end && (*p == 'E' || *p == 'e')) {
        p++;
        int eneg = 0, ed = 0;
        if (p < end && (*p == '-' || *p == '+')) eneg = *p++ == '-';
        for (; p < end && (unsigned)*p - '0' < 10; p++, ed++) k = k * 10 + (*p - '0');
        if (ed < 1 || ed > 3) return -1;
        if (eneg) k = -k;
    }
    if (p != end) return -1; /* a gap, a trailing character: not one right-aligned token */
    k -= frac;
    if (m >= ((uint64_t)1 << 53) || k < -22 || k > 22) return -1;
    double v = (double)m; /* exact below 2**53 */
    v = k >= 0 ? v * P10[k] : v / P10[-k];
    *out = neg ? -v : v;
    return 0;
}

/* parse_fields(table, out, rows, stride, offset, width, ncols, cols) -> -1, or the flat index
 * row * ncols + col of the first field it declines. table: rows of `stride` bytes; field c of row
 * r is width bytes at r * stride + offset + c * width. out: float64 (rows, ncols), C order, written
 * only at the columns named in `cols` (bytes of column indices). */
static PyObject *parse_fields(PyObject *self, PyObject *args) {
    Py_buffer tab, out, cols;
    Py_ssize_t rows, stride, offset, width, ncols;
    if (!PyArg_ParseTuple(args, "y*w*nnnnny*", &tab, &out, &rows, &stride, &offset, &width, &ncols,
                          &cols))
        return NULL;
    Py_ssize_t bad = -1;
    const unsigned char *c = (const unsigned char *)cols.buf;
    int ok = rows >= 0 && width > 0 && offset >= 0 && ncols > 0 &&
             out.len >= (Py_ssize_t)(rows * ncols * sizeof(double)) &&
             (rows == 0 || (rows - 1) * stride + offset + ncols * width <= tab.len);
    for (Py_ssize_t j = 0; ok && j < cols.len; j++) ok = c[j] < ncols;
    if (!ok) {
        PyBuffer_Release(&tab);
        PyBuffer_Release(&out);
        PyBuffer_Release(&cols);
        PyErr_SetString(PyExc_ValueError, "parse_fields: buffer sizes do not match the layout");
        return NULL;
    }
    const unsigned char *t = (const unsigned char *)tab.buf;
    double *o = (double *)out.buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = 0; r < rows && bad < 0; r++) {
        const unsigned char *row = t + r * stride + offset;
        for (Py_ssize_t j = 0; j < cols.len; j++) {
            const unsigned char *f = row + c[j] * width;
            if (field(f, f + width, o + r * ncols + c[j])) {
                bad = r * ncols + c[j];
                break;
            }
        }
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&tab);
    PyBuffer_Release(&out);
    PyBuffer_Release(&cols);
    return PyLong_FromSsize_t(bad);
}

static PyMethodDef methods[] = {
    {"parse_fields", parse_fields, METH_VARARGS,
     "parse_fields(table, out, rows, stride, offset, width, ncols, cols) -> -1 or the flat index "
     "of the first field outside the exact fast path."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_fixed_width_c",
                                    "Exact fixed-width decimal fields in C (optional).", -1,
                                    methods};

PyMODINIT_FUNC PyInit__fixed_width_c(void) { return PyModule_Create(&module); }
