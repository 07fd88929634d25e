/* Structural validation of .vdb files before OpenVDB reads them (C++, used
 * by media/vdb_io.cpp only).
 *
 * OpenVDB 10's readers trust their input: a short read leaves a variable as
 * it was and carries on, a string length or metadata count from the file is
 * allocated as given, and io::bloscFromStream copies a block's announced
 * "uncompressed" size into a buffer of the size the node expects before it
 * compares the two (a heap overflow). vdb_scan_file and vdb_check_grid walk
 * the bytes OpenVDB is about to read, in the order and with the layout it
 * reads them, and throw vdb_failure at the first thing OpenVDB would mishandle
 * or reject; what reaches OpenVDB afterwards is a file whose every length,
 * count and block size has been checked against the bytes that hold it. */
#ifndef PBDR_MEDIA_VDB_SCAN_HPP
#define PBDR_MEDIA_VDB_SCAN_HPP

#include <stdint.h>

#include <ios>
#include <istream>
#include <stdexcept>
#include <string>
#include <vector>

extern "C" {
#include "pbdr.h"
}

/* A failure detected by pbdr's VDB code, carrying its pbdr status; reported
 * by media/vdb_io.cpp as "<path>: <message>". */
struct vdb_failure : std::runtime_error {
    pbdr_status status;
    vdb_failure(pbdr_status st, const std::string &msg) : std::runtime_error(msg), status(st) {}
};

struct vdb_descriptor {
    std::string unique_name, name, type, parent; /* type without the "_HalfFloat" suffix */
    bool half = false;                           /* the type's suffix (the grid's metadata decides) */
    std::streamoff start = 0;                    /* where the descriptor begins */
    int64_t grid_pos = 0, block_pos = 0, end_pos = 0; /* seekable files only */
};

struct vdb_scan {
    uint32_t version = 0;
    bool seekable = false;             /* written by io::File (with grid offsets) */
    std::streamoff grids_start = 0;    /* first descriptor */
    std::vector<vdb_descriptor> grids; /* every grid's descriptor */
};

/* Walks the header, the file metadata and every grid descriptor of the file
 * open on is (size bytes). Files written as a stream (no grid offsets) are
 * read by OpenVDB grid after grid, so each of their grids is walked in full
 * here; in a seekable file only the grids pbdr reads need vdb_check_grid. */
vdb_scan vdb_scan_file(std::istream &is, uint64_t size);

/* Walks grid d of a seekable file in full (compression flags, metadata,
 * transform, tree topology and every value block) and checks that its tree
 * ends where the descriptor says. Throws PBDR_ERROR_UNSUPPORTED for a
 * non-affine transform or a tree layout the walk does not know. */
void vdb_check_grid(std::istream &is, uint64_t size, const vdb_scan &scan, const vdb_descriptor &d);

#endif
