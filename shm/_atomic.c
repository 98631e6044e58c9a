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
#include <string.h>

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

static PyObject *load_with(PyObject *const *args, Py_ssize_t nargs, const char *name, memory_order order)
{
    Py_buffer view;
    if (check_nargs(nargs, 2, name) < 0)
        return NULL;
    _Atomic uint64_t *w = word_at(args[0], args[1], &view, 0);
    if (w == NULL)
        return NULL;
    uint64_t v = atomic_load_explicit(w, order);
    PyBuffer_Release(&view);
    return PyLong_FromUnsignedLongLong(v);
}

static PyObject *store_with(PyObject *const *args, Py_ssize_t nargs, const char *name, memory_order order)
{
    Py_buffer view;
    if (check_nargs(nargs, 3, name) < 0)
        return NULL;
    uint64_t v = PyLong_AsUnsignedLongLong(args[2]);
    if (v == (uint64_t)-1 && PyErr_Occurred())
        return NULL;
    _Atomic uint64_t *w = word_at(args[0], args[1], &view, 1);
    if (w == NULL)
        return NULL;
    atomic_store_explicit(w, v, order);
    PyBuffer_Release(&view);
    Py_RETURN_NONE;
}

static PyObject *load_acquire(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    return load_with(args, nargs, "load_acquire", memory_order_acquire);
}

static PyObject *load_seq_cst(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    return load_with(args, nargs, "load_seq_cst", memory_order_seq_cst);
}

static PyObject *store_release(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    return store_with(args, nargs, "store_release", memory_order_release);
}

static PyObject *store_seq_cst(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    return store_with(args, nargs, "store_seq_cst", memory_order_seq_cst);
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


static PyObject *rmw(PyObject *const *args, Py_ssize_t nargs, const char *name, int op)
{
    Py_buffer view;
    if (check_nargs(nargs, 3, name) < 0)
        return NULL;
    uint64_t arg = PyLong_AsUnsignedLongLong(args[2]);
    if (arg == (uint64_t)-1 && PyErr_Occurred())
        return NULL;
    _Atomic uint64_t *w = word_at(args[0], args[1], &view, 1);
    if (w == NULL)
        return NULL;
    uint64_t old;
    switch (op) {
    case 0: old = atomic_fetch_or_explicit(w, arg, memory_order_seq_cst); break;
    case 1: old = atomic_fetch_and_explicit(w, arg, memory_order_seq_cst); break;
    default: old = atomic_exchange_explicit(w, arg, memory_order_seq_cst); break;
    }
    PyBuffer_Release(&view);
    return PyLong_FromUnsignedLongLong(old);
}

static PyObject *fetch_or(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    return rmw(args, nargs, "fetch_or", 0);
}

static PyObject *fetch_and(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    return rmw(args, nargs, "fetch_and", 1);
}

static PyObject *exchange(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    return rmw(args, nargs, "exchange", 2);
}

/*
 * commit_publish(buf, cell_base, lock, seq, write_ns, sim_time, frame_id, meta_len, payload,
 *                published_off, waiters_off) -> waiters mask
 *
 * The end of a seqlock write in one call, because on a 2-core VM every interpreted step after a
 * 33 ms sleep costs tens of microseconds with cold caches: fill the cell header, release the cell
 * (lock + 1, even), publish `seq`, and take the bitmask of readers waiting for a wake-up.
 */
static PyObject *commit_publish(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view;
    if (check_nargs(nargs, 11, "commit_publish") < 0)
        return NULL;
    Py_ssize_t base = PyLong_AsSsize_t(args[1]);
    uint64_t lock = PyLong_AsUnsignedLongLong(args[2]);
    uint64_t seq = PyLong_AsUnsignedLongLong(args[3]);
    uint64_t write_ns = PyLong_AsUnsignedLongLong(args[4]);
    double sim_time = PyFloat_AsDouble(args[5]);
    int64_t frame_id = PyLong_AsLongLong(args[6]);
    uint64_t meta_len = PyLong_AsUnsignedLongLong(args[7]);
    uint64_t payload = PyLong_AsUnsignedLongLong(args[8]);
    if (PyErr_Occurred())
        return NULL;
    _Atomic uint64_t *published = word_at(args[0], args[9], &view, 1);
    if (published == NULL)
        return NULL;
    Py_ssize_t woff = PyLong_AsSsize_t(args[10]);
    if ((woff == -1 && PyErr_Occurred()) || woff < 0 || woff + 8 > view.len || (woff & 7) ||
        base < 0 || base + 64 > view.len || (base & 7)) {
        PyBuffer_Release(&view);
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "commit_publish: offsets out of bounds or not aligned");
        return NULL;
    }
    char *cell = (char *)view.buf + base;
    uint64_t *hdr = (uint64_t *)cell;
    hdr[1] = seq;
    hdr[2] = write_ns;
    memcpy(&hdr[3], &sim_time, 8);
    memcpy(&hdr[4], &frame_id, 8);
    hdr[5] = meta_len;
    hdr[6] = payload;
    hdr[7] = 0;
    atomic_store_explicit((_Atomic uint64_t *)cell, lock + 1, memory_order_release);
    atomic_store_explicit(published, seq, memory_order_seq_cst);
    uint64_t waiters = atomic_exchange_explicit((_Atomic uint64_t *)((char *)view.buf + woff), 0,
                                                memory_order_seq_cst);
    PyBuffer_Release(&view);
    return PyLong_FromUnsignedLongLong(waiters);
}

/*
 * snapshot_header(buf, cell_base, meta_offset, meta_max)
 *     -> (lock, seq, write_ns, sim_time, frame_id, meta bytes) or None
 *
 * The reader's side of the seqlock for a cell's header and metadata in one call: None if the cell
 * is being written or was rewritten while being copied. The returned `lock` lets the caller
 * validate array copies or views made afterwards (fence_acquire, then compare the lock again).
 */
static PyObject *snapshot_header(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer view;
    if (check_nargs(nargs, 4, "snapshot_header") < 0)
        return NULL;
    Py_ssize_t meta_off = PyLong_AsSsize_t(args[2]);
    Py_ssize_t meta_max = PyLong_AsSsize_t(args[3]);
    if (PyErr_Occurred())
        return NULL;
    _Atomic uint64_t *lockp = word_at(args[0], args[1], &view, 0);
    if (lockp == NULL)
        return NULL;
    char *cell = (char *)lockp;
    if (meta_off < 64 || meta_max < 0 || (cell - (char *)view.buf) + meta_off + meta_max > view.len) {
        PyBuffer_Release(&view);
        PyErr_SetString(PyExc_ValueError, "snapshot_header: metadata area out of bounds");
        return NULL;
    }
    uint64_t v1 = atomic_load_explicit(lockp, memory_order_acquire);
    if (v1 & 1) {
        PyBuffer_Release(&view);
        Py_RETURN_NONE;
    }
    uint64_t hdr[8];
    memcpy(hdr, cell, 64);
    uint64_t meta_len = hdr[5] > (uint64_t)meta_max ? (uint64_t)meta_max : hdr[5];
    char small[256];
    char *meta = meta_len <= sizeof(small) ? small : PyMem_Malloc(meta_len ? meta_len : 1);
    if (meta == NULL) {
        PyBuffer_Release(&view);
        return PyErr_NoMemory();
    }
    memcpy(meta, cell + meta_off, meta_len);
    atomic_thread_fence(memory_order_acquire);
    uint64_t v2 = atomic_load_explicit(lockp, memory_order_relaxed);
    PyBuffer_Release(&view);
    PyObject *result;
    if (v1 != v2) {
        result = Py_NewRef(Py_None);
    } else {
        double sim_time;
        int64_t frame_id;
        memcpy(&sim_time, &hdr[3], 8);
        memcpy(&frame_id, &hdr[4], 8);
        result = Py_BuildValue("(KKKdLy#)", (unsigned long long)v1, (unsigned long long)hdr[1],
                               (unsigned long long)hdr[2], sim_time, (long long)frame_id, meta,
                               (Py_ssize_t)meta_len);
    }
    if (meta != small)
        PyMem_Free(meta);
    return result;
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
    {"fetch_or", (PyCFunction)(void (*)(void))fetch_or, METH_FASTCALL,
     "fetch_or(buf, off, bits) -> old: seq_cst read-modify-write."},
    {"fetch_and", (PyCFunction)(void (*)(void))fetch_and, METH_FASTCALL,
     "fetch_and(buf, off, bits) -> old: seq_cst read-modify-write."},
    {"exchange", (PyCFunction)(void (*)(void))exchange, METH_FASTCALL,
     "exchange(buf, off, value) -> old: seq_cst swap."},
    {"commit_publish", (PyCFunction)(void (*)(void))commit_publish, METH_FASTCALL,
     "commit_publish(buf, base, lock, seq, write_ns, sim_time, frame_id, meta_len, payload, "
     "published_off, waiters_off) -> waiters: finish a seqlock write and publish it."},
    {"snapshot_header", (PyCFunction)(void (*)(void))snapshot_header, METH_FASTCALL,
     "snapshot_header(buf, base, meta_offset, meta_max) -> (lock, seq, write_ns, sim_time, frame_id, "
     "meta) or None: a consistent copy of a cell's header and metadata."},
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
