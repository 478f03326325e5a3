/* The Huffman walk of collector/camera/check.py in C: does a baseline single-component JPEG's
 * entropy data hold exactly the declared number of 8x8 blocks?
 *
 * walk(dc, ac, blocks, entropy) -> int
 *   dc, ac   65536 native uint16 each (any buffer): 16-bit code prefix -> length << 8 | symbol,
 *            0 = no code (built by jpeg_check._lookup)
 *   blocks   number of 8x8 blocks the header declares
 *   entropy  the entropy data as on the wire (byte-stuffed: FF 00 stands for FF)
 * Returns 0 complete, 1 short, 2 invalid, 3 extra (jpeg_check.ScanResult's order). The walk
 * is the reference walk of jpeg_check._scan_entropy_py step for step (same 24-bit window, same
 * checks in the same order), so both give the same answer on any input; it runs without the GIL.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define LOOKUP_SIZE 65536

enum { COMPLETE = 0, SHORT = 1, INVALID = 2, EXTRA = 3 };

static int walk_blocks(const uint16_t *dc, const uint16_t *ac, long long blocks,
                       const unsigned char *data, long long total_bits) {
    /* data holds total_bits / 8 bytes followed by 3 zero bytes */
    long long pos = 0;
    for (long long b = 0; b < blocks; b++) {
        /* DC: one code, then its magnitude bits */
        if (pos >= total_bits) return SHORT;
        long long i = pos >> 3;
        uint32_t window = ((uint32_t)data[i] << 16 | (uint32_t)data[i + 1] << 8 | data[i + 2]) >>
                          (8 - (pos & 7));
        uint16_t entry = dc[window & 0xFFFF];
        if (entry == 0) return INVALID;
        pos += entry >> 8;
        pos += entry & 0xFF;
        /* AC: run/size codes up to the end of block or the 64th coefficient */
        int k = 1;
        for (;;) {
            if (pos >= total_bits) return SHORT;
            i = pos >> 3;
            window = ((uint32_t)data[i] << 16 | (uint32_t)data[i + 1] << 8 | data[i + 2]) >>
                     (8 - (pos & 7));
            entry = ac[window & 0xFFFF];
            if (entry == 0) return INVALID;
            pos += entry >> 8;
            int symbol = entry & 0xFF;
            int run = symbol >> 4, bits = symbol & 0x0F;
            if (bits == 0) {
                if (run != 15) break; /* end of block */
                k += 16;
            } else {
                k += run + 1;
                pos += bits;
            }
            if (k > 64) return INVALID;
            if (k == 64) break;
        }
    }
    if (pos > total_bits) return SHORT;
    return total_bits - pos >= 8 ? EXTRA : COMPLETE;
}

static int table_buffer(PyObject *obj, Py_buffer *view, const char *name) {
    if (PyObject_GetBuffer(obj, view, PyBUF_SIMPLE) < 0) return -1;
    if (view->len != LOOKUP_SIZE * (Py_ssize_t)sizeof(uint16_t)) {
        PyErr_Format(PyExc_ValueError, "%s: a lookup table of %d uint16 (%zd bytes) expected, got %zd bytes",
                     name, LOOKUP_SIZE, (Py_ssize_t)(LOOKUP_SIZE * sizeof(uint16_t)), view->len);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

static PyObject *jpegscan_walk(PyObject *self, PyObject *args) {
    PyObject *dc_obj, *ac_obj, *entropy_obj;
    long long blocks;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOLO:walk", &dc_obj, &ac_obj, &blocks, &entropy_obj)) return NULL;
    if (blocks < 0) {
        PyErr_SetString(PyExc_ValueError, "blocks must be >= 0");
        return NULL;
    }
    Py_buffer dc, ac, entropy;
    if (table_buffer(dc_obj, &dc, "dc") < 0) return NULL;
    if (table_buffer(ac_obj, &ac, "ac") < 0) {
        PyBuffer_Release(&dc);
        return NULL;
    }
    if (PyObject_GetBuffer(entropy_obj, &entropy, PyBUF_SIMPLE) < 0) {
        PyBuffer_Release(&dc);
        PyBuffer_Release(&ac);
        return NULL;
    }
    unsigned char *data = malloc((size_t)entropy.len + 3);
    if (data == NULL) {
        PyBuffer_Release(&dc);
        PyBuffer_Release(&ac);
        PyBuffer_Release(&entropy);
        return PyErr_NoMemory();
    }
    int result;
    Py_BEGIN_ALLOW_THREADS
    /* unstuff: FF 00 -> FF, left to right (bytes.replace(b"\xff\x00", b"\xff")) */
    const unsigned char *in = entropy.buf;
    Py_ssize_t n = entropy.len, out = 0;
    for (Py_ssize_t j = 0; j < n; j++) {
        unsigned char c = in[j];
        data[out++] = c;
        if (c == 0xFF && j + 1 < n && in[j + 1] == 0x00) j++;
    }
    data[out] = data[out + 1] = data[out + 2] = 0;
    result = walk_blocks(dc.buf, ac.buf, blocks, data, (long long)out * 8);
    Py_END_ALLOW_THREADS
    free(data);
    PyBuffer_Release(&dc);
    PyBuffer_Release(&ac);
    PyBuffer_Release(&entropy);
    return PyLong_FromLong(result);
}

static PyMethodDef jpegscan_methods[] = {
    {"walk", jpegscan_walk, METH_VARARGS,
     "walk(dc, ac, blocks, entropy) -> 0 complete, 1 short, 2 invalid, 3 extra"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef jpegscan_module = {
    PyModuleDef_HEAD_INIT,
    "collector.camera._jpegscan",
    "The Huffman walk of collector.camera.check, in C (runs without the GIL).",
    -1,
    jpegscan_methods,
    NULL,
    NULL,
    NULL,
    NULL,
};

PyMODINIT_FUNC PyInit__jpegscan(void) { return PyModule_Create(&jpegscan_module); }
