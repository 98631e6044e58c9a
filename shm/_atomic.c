/*
 * Acquire/release atomics on 8-byte words inside a Python buffer (an mmap of shared memory).
 *
 * Why a compiled extension: plain Python stores into an mmap are ordinary memory writes with no
 * ordering guarantee. They happen to work on x86 (TSO) but not on ARM (Jetson-class robot
 * computers), where a reader may see a sequence counter change before the payload it guards.
 * C11 <stdatomic.h> gives the orderings a seqlock needs, including standalone fences, which the
 * `atomics` package does not expose.
 *
 * Every function takes (buffer, offset); the offset must be 8-byte aligned and inside the buffer.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdatomic.h>
#include <stdint.h>

static _Atomic uint64_t *word_at(PyObject *buf_obj, PyObject *off_obj, Py_buffer *view, int writable)
{
    Py_ssize_t off = PyLong_AsSsize_t(off_obj);
    if (off == -1 && PyErr_Occurred())
        return NULL;
    if (PyObject_GetBuffer(buf_obj, view, writable ? PyBUF_WRITABLE : PyBUF_SIMPLE) != 0)
        return NULL;
    if (off < 0 || off + 8 > view->len || (((uintptr_t)view->buf + (uintptr_t)off) & 7u) != 0) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_ValueError, "atomic word at offset %zd is out of bounds or not 8-byte aligned", off);
        return NULL;
    }
    return (_Atomic uint64_t *)((char *)view->buf + off);
}

static int check_nargs(Py_ssize_t nargs, Py_ssize_t want, const char *name)
{
    if (nargs != want) {
        PyErr_Format(PyExc_TypeError, "%s() takes %zd arguments (%zd given)", name, want, nargs);
        return -1;
    }
    return 0;
}

static PyObject *load_acquire(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view;
    if (check_nargs(nargs, 2, "load_acquire") < 0)
        return NULL;
    _Atomic uint64_t *w = word_at(args[0], args[1], &view, 0);
    if (w == NULL)
        return NULL;
    uint64_t v = atomic_load_explicit(w, memory_order_acquire);
    PyBuffer_Release(&view);
    return PyLong_FromUnsignedLongLong(v);
}

static PyObject *store_release(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view;
    if (check_nargs(nargs, 3, "store_release") < 0)
        return NULL;
    uint64_t v = PyLong_AsUnsignedLongLong(args[2]);
    if (v == (uint64_t)-1 && PyErr_Occurred())
        return NULL;
    _Atomic uint64_t *w = word_at(args[0], args[1], &view, 1);
    if (w == NULL)
        return NULL;
    atomic_store_explicit(w, v, memory_order_release);
    PyBuffer_Release(&view);
    Py_RETURN_NONE;
}

static PyObject *load_seq_cst(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view;
    if (check_nargs(nargs, 2, "load_seq_cst") < 0)
        return NULL;
    _Atomic uint64_t *w = word_at(args[0], args[1], &view, 0);
    if (w == NULL)
        return NULL;
    uint64_t v = atomic_load_explicit(w, memory_order_seq_cst);
    PyBuffer_Release(&view);
    return PyLong_FromUnsignedLongLong(v);
}

static PyObject *store_seq_cst(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view;
    if (check_nargs(nargs, 3, "store_seq_cst") < 0)
        return NULL;
    uint64_t v = PyLong_AsUnsignedLongLong(args[2]);
    if (v == (uint64_t)-1 && PyErr_Occurred())
        return NULL;
    _Atomic uint64_t *w = word_at(args[0], args[1], &view, 1);
    if (w == NULL)
        return NULL;
    atomic_store_explicit(w, v, memory_order_seq_cst);
    PyBuffer_Release(&view);
    Py_RETURN_NONE;
}

static PyObject *fetch_add(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view;
    if (check_nargs(nargs, 3, "fetch_add") < 0)
        return NULL;
    uint64_t d = PyLong_AsUnsignedLongLong(args[2]);
    if (d == (uint64_t)-1 && PyErr_Occurred())
        return NULL;
    _Atomic uint64_t *w = word_at(args[0], args[1], &view, 1);
    if (w == NULL)
        return NULL;
    uint64_t old = atomic_fetch_add_explicit(w, d, memory_order_acq_rel);
    PyBuffer_Release(&view);
    return PyLong_FromUnsignedLongLong(old);
}

static PyObject *compare_exchange(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view;
    if (check_nargs(nargs, 4, "compare_exchange") < 0)
        return NULL;
    uint64_t expected = PyLong_AsUnsignedLongLong(args[2]);
    if (expected == (uint64_t)-1 && PyErr_Occurred())
        return NULL;
    uint64_t desired = PyLong_AsUnsignedLongLong(args[3]);
    if (desired == (uint64_t)-1 && PyErr_Occurred())
        return NULL;
    _Atomic uint64_t *w = word_at(args[0], args[1], &view, 1);
    if (w == NULL)
        return NULL;
    int ok = atomic_compare_exchange_strong_explicit(w, &expected, desired, memory_order_acq_rel,
                                                     memory_order_acquire);
    PyBuffer_Release(&view);
    return PyBool_FromLong(ok);
}

static PyObject *fence_acquire(PyObject *self, PyObject *unused)
{
    atomic_thread_fence(memory_order_acquire);
    Py_RETURN_NONE;
}

static PyObject *fence_release(PyObject *self, PyObject *unused)
{
    atomic_thread_fence(memory_order_release);
    Py_RETURN_NONE;
}

static PyObject *fence_seq_cst(PyObject *self, PyObject *unused)
{
    atomic_thread_fence(memory_order_seq_cst);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"load_acquire", (PyCFunction)(void (*)(void))load_acquire, METH_FASTCALL,
     "load_acquire(buf, off) -> int: 64-bit load with acquire ordering."},
    {"store_release", (PyCFunction)(void (*)(void))store_release, METH_FASTCALL,
     "store_release(buf, off, value): 64-bit store with release ordering."},
    {"load_seq_cst", (PyCFunction)(void (*)(void))load_seq_cst, METH_FASTCALL,
     "load_seq_cst(buf, off) -> int: sequentially consistent 64-bit load."},
    {"store_seq_cst", (PyCFunction)(void (*)(void))store_seq_cst, METH_FASTCALL,
     "store_seq_cst(buf, off, value): sequentially consistent 64-bit store."},
    {"fetch_add", (PyCFunction)(void (*)(void))fetch_add, METH_FASTCALL,
     "fetch_add(buf, off, delta) -> old: acq_rel read-modify-write."},
    {"compare_exchange", (PyCFunction)(void (*)(void))compare_exchange, METH_FASTCALL,
     "compare_exchange(buf, off, expected, desired) -> bool: acq_rel CAS."},
    {"fence_acquire", fence_acquire, METH_NOARGS, "Acquire fence."},
    {"fence_release", fence_release, METH_NOARGS, "Release fence."},
    {"fence_seq_cst", fence_seq_cst, METH_NOARGS, "Sequentially consistent fence."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_atomic",
                                    "Acquire/release atomics on shared-memory buffers.", -1, methods};

PyMODINIT_FUNC PyInit__atomic(void)
{
    return PyModule_Create(&module);
}
