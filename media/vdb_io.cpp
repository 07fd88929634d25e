/* OpenVDB .vdb files <-> pbdr sparse grids (with media/vdb_scan.cpp, the
 * project's only C++ over OpenVDB).
 *
 * This file and media/vdb_scan.cpp make up the module pbdr-vdb.so, which
 * libpbdr opens the first time a .vdb file is read or written
 * (media/vdb_module.h): everything here is reached through the table that
 * pbdr_vdb_module_open returns (media/grid_io.h's .vdb functions plus
 * test-support writers), and everything of libpbdr's it calls, through the
 * host table it is given (`host->`); media/vdb_scan.cpp validates a file's
 * structure before OpenVDB reads it. No C++ exception crosses that
 * boundary: each entry point runs its body inside vdb_guard, which turns
 * OpenVDB, standard-library and unknown exceptions into a pbdr_status whose
 * message names the file.
 *
 * Conventions. OpenVDB and pbdr share the index space: voxel (i, j, k) has its
 * centre at integer index coordinates (i, j, k). OpenVDB's Mat4d multiplies row
 * vectors (p' = p * M, translation in row 3); pbdr's mat4 multiplies column
 * vectors (p' = M p, translation in column 3), so matrices are transposed on
 * the way in and out. */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <fstream>
#include <iostream>
#include <mutex>
#include <new>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <openvdb/openvdb.h>
#include <openvdb/io/File.h>
#include <openvdb/io/GridDescriptor.h>
#include <openvdb/io/Stream.h>
#include <openvdb/math/Maps.h>
#include <openvdb/math/Transform.h>
#include <openvdb/tools/Interpolation.h>

/* The C headers have no extern "C" guards of their own (pbdr.h and grid_io.h
 * do; nesting is harmless). System headers are included above so that their
 * guards keep them out of this C-linkage block. */
extern "C" {
#include "core/fileio.h"
#include "media/grid.h"
#include "media/vdb_module.h"
}
#include "media/vdb_scan.hpp"

namespace {

/* libpbdr's functions (pbdr_vdb_module_open sets it before any other call). */
const vdb_host *host;

/* A failure already recorded in the context by a C function (grid_*):
 * vdb_guard only prefixes the path. */
struct c_failure {
    pbdr_status status;
};

void vdb_check(pbdr_status st)
{
    if (st != PBDR_OK)
        throw c_failure{st};
}

/* openvdb::initialize registers grid, map and metadata types in global
 * registries; it is idempotent but not documented as safe to race.
 * DelayedLoadMetadata (the "file_delayed_load" table io::File writes into each
 * grid, used only to seek through memory-mapped files) is unregistered, so that
 * reading keeps it as opaque bytes: its reader resizes to an element count
 * taken from the file (an 18 KB file asked for 4 GB). Writing needs no
 * registry. */
void vdb_init()
{
    static std::once_flag once;
    std::call_once(once, [] {
        openvdb::initialize();
        openvdb::io::DelayedLoadMetadata::unregisterType();
    });
}

/* Runs body() and maps every exception to a status. openvdb_status is the
 * status for OpenVDB's own exceptions: PARSE while reading (a file that opened
 * but fails to decode is malformed), IO while writing. */
template <class F>
pbdr_status vdb_guard(pbdr_context *ctx, const char *path, pbdr_status openvdb_status, F &&body)
{
    const char *p = path ? path : "(null)";
    try {
        body();
        return PBDR_OK;
    } catch (const c_failure &e) {
        /* grid_* messages lack the path; core/fileio.c's name it already. */
        const size_t n = strlen(p);
        if (!ctx || strncmp(host->last_error(ctx), p, n) != 0 || host->last_error(ctx)[n] != ':')
            host->error_prefix(ctx, "%s", p);
        return e.status;
    } catch (const vdb_failure &e) {
        return host->fail(ctx, e.status, "%s: %s", p, e.what());
    } catch (const openvdb::KeyError &e) {
        /* Raised for grid, map or metadata types this OpenVDB build does not know. */
        return host->fail(ctx, PBDR_ERROR_UNSUPPORTED, "%s: OpenVDB: %s", p, e.what());
    } catch (const openvdb::Exception &e) {
        return host->fail(ctx, openvdb_status, "%s: OpenVDB: %s", p, e.what());
    } catch (const std::ios_base::failure &) {
        /* the reading stream has exceptions on: a short read */
        return host->fail(ctx, openvdb_status, "%s: truncated or corrupt file (read past the end)", p);
    } catch (const std::bad_alloc &) {
        return host->fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", p);
    } catch (const std::exception &e) {
        /* e.g. std::length_error from a corrupt length OpenVDB trusted */
        return host->fail(ctx, openvdb_status, "%s: %s", p, e.what());
    } catch (...) {
        return host->fail(ctx, PBDR_ERROR_INTERNAL, "%s: unknown C++ exception", p);
    }
}

/* ------------------------------------------------------------ value types */

template <class T> struct vdb_value;
template <> struct vdb_value<float> {
    static constexpr int channels = 1;
    static void to_floats(float v, float *out) { out[0] = v; }
    static float from_floats(const float *in) { return in[0]; }
};
template <> struct vdb_value<openvdb::Vec3s> {
    static constexpr int channels = 3;
    static void to_floats(const openvdb::Vec3s &v, float *out)
    {
        out[0] = v.x();
        out[1] = v.y();
        out[2] = v.z();
    }
    static openvdb::Vec3s from_floats(const float *in) { return openvdb::Vec3s(in[0], in[1], in[2]); }
};

/* A readable name for a grid's value type in messages. */
std::string vdb_type_name(const openvdb::GridBase &g)
{
    const std::string t = g.valueType();
    if (t.rfind("ptdataidx", 0) == 0)
        return "point data";
    return t;
}

/* ------------------------------------------------------------- transforms */

mat4 mat4_from_vdb(const openvdb::math::Transform &xf)
{
    const openvdb::Mat4d a = xf.baseMap()->getAffineMap()->getMat4();
    mat4 m;
    for (int r = 0; r < 4; r++)
        for (int c = 0; c < 4; c++)
            m.m[4 * r + c] = a(c, r);
    return m;
}

openvdb::math::Transform::Ptr vdb_from_mat4(const mat4 &m)
{
    const double *e = m.m;
    if (e[12] != 0.0 || e[13] != 0.0 || e[14] != 0.0 || e[15] != 1.0)
        throw vdb_failure(PBDR_ERROR_INVALID_ARGUMENT, "index_to_world is not affine (bottom row is not 0 0 0 1)");
    for (int i = 0; i < 16; i++)
        if (!std::isfinite(e[i]))
            throw vdb_failure(PBDR_ERROR_NUMERIC, "index_to_world has a non-finite entry");
    openvdb::Mat4d a;
    for (int r = 0; r < 4; r++)
        for (int c = 0; c < 4; c++)
            a(c, r) = e[4 * r + c];
    /* An AffineMap keeps the matrix exactly as given (createLinearTransform
     * would simplify it to a scale/translate map when it can, which is
     * equivalent but not bit-identical on the way back). Throws
     * ArithmeticError for a (nearly) singular matrix. */
    openvdb::math::MapBase::Ptr map(new openvdb::math::AffineMap(a));
    return openvdb::math::Transform::Ptr(new openvdb::math::Transform(map));
}

/* ---------------------------------------------------------------- reading */

/* A readable type for a descriptor's grid type name, e.g. "Tree_float_5_4_3" -> "float". */
std::string vdb_type_name(const std::string &grid_type)
{
    if (!openvdb::GridBase::isRegistered(grid_type))
        return grid_type;
    return vdb_type_name(*openvdb::GridBase::createGrid(grid_type));
}

/* Archive's stream-level reading, which io::File wraps around a stream it
 * owns; here the stream is ours, with exceptions on. The steps mirror
 * io::File::open and File::readGrid. */
struct vdb_archive_reader : openvdb::io::Archive {
    using grid_map = NamedGridMap; /* unique name -> grid */
    openvdb::io::StreamMetadata::Ptr stream_meta; /* referenced by the stream while reading */

    void begin(std::istream &is, bool seekable)
    {
        is.seekg(0, std::ios_base::beg);
        readHeader(is);
        stream_meta.reset(new openvdb::io::StreamMetadata);
        stream_meta->setSeekable(seekable);
        openvdb::io::setStreamMetadataPtr(is, stream_meta, /*transfer=*/false);
        setFormatVersion(is);
        setLibraryVersion(is);
        setDataCompression(is);
    }

    /* Reads one descriptor and its grid at the stream's position. */
    openvdb::GridBase::Ptr read_next(std::istream &is, openvdb::io::GridDescriptor &gd, bool seekable)
    {
        openvdb::GridBase::Ptr g = gd.read(is); /* LookupError for unregistered grid types */
        if (seekable)
            gd.seekToGrid(is);
        openvdb::io::Archive::readGrid(g, gd, is);
        return g;
    }

    void connect(const openvdb::io::GridDescriptor &gd, const grid_map &grids) const
    {
        connectInstance(gd, grids);
    }
};

bool vdb_type_loadable(const std::string &grid_type)
{
    return grid_type == openvdb::FloatGrid::gridType() || grid_type == openvdb::Vec3SGrid::gridType();
}

/* Chooses among (name, type) pairs: the grid named want, or with no explicit
 * name, the only float grid. Returns the index or throws listing the grids. */
size_t vdb_choose(const std::vector<std::pair<std::string, std::string>> &grids, const char *grid_name)
{
    const bool named = grid_name && grid_name[0];
    const std::string want = named ? grid_name : "density";
    for (size_t i = 0; i < grids.size(); i++)
        if (grids[i].first == want)
            return i;
    if (!named) {
        size_t floats = 0, only = 0;
        for (size_t i = 0; i < grids.size(); i++)
            if (grids[i].second == openvdb::FloatGrid::gridType()) {
                floats++;
                only = i;
            }
        if (floats == 1)
            return only;
    }
    std::string list;
    for (const auto &g : grids)
        list += (list.empty() ? "'" : ", '") + g.first + "' (" + vdb_type_name(g.second) + ")";
    throw vdb_failure(PBDR_ERROR_INVALID_ARGUMENT, "no grid named '" + want + "'" +
                                                       (named ? "" : " and not exactly one float grid") +
                                                       "; the file holds " +
                                                       (list.empty() ? std::string("no grids") : list));
}

/* Opens path and reads the float (or vec3s) grid that grid_name selects: the
 * grid of that name; when no name was given and there is no "density" grid,
 * the file's only float grid. */
/* OpenVDB prints warnings about what it reads straight to std::cerr (e.g.
 * "multi-buffer trees are no longer supported" for a corrupt buffer count,
 * from header code instantiated here); pbdr's errors are one line from the
 * caller, so std::cerr is silenced while a file is read. The stream is
 * process-wide: reads are serialised (loading is rare next to rendering). */
struct vdb_quiet_cerr {
    std::lock_guard<std::mutex> lock;
    std::ostringstream sink;
    std::streambuf *saved;
    vdb_quiet_cerr() : lock(mutex()), saved(std::cerr.rdbuf(sink.rdbuf())) {}
    ~vdb_quiet_cerr() { std::cerr.rdbuf(saved); }
    static std::mutex &mutex()
    {
        static std::mutex m;
        return m;
    }
};

openvdb::GridBase::Ptr vdb_read_grid(const char *path, const char *grid_name)
{
    vdb_init();
    vdb_quiet_cerr quiet;
    struct stat st;
    if (stat(path, &st) != 0)
        throw vdb_failure(PBDR_ERROR_IO, std::string("cannot open file: ") + strerror(errno));
    if (!S_ISREG(st.st_mode))
        throw vdb_failure(PBDR_ERROR_IO, "not a regular file");
    if (st.st_size == 0)
        throw vdb_failure(PBDR_ERROR_PARSE, "empty file (not a VDB file)");
    std::ifstream is(path, std::ios_base::in | std::ios_base::binary);
    if (!is)
        throw vdb_failure(PBDR_ERROR_IO, std::string("cannot open file: ") + strerror(errno));
    is.exceptions(std::ios_base::failbit | std::ios_base::badbit);

    const vdb_scan scan = vdb_scan_file(is, (uint64_t)st.st_size);
    vdb_archive_reader reader;
    reader.begin(is, scan.seekable);
    openvdb::GridBase::Ptr grid;
    std::string grid_type;
    if (scan.seekable) {
        /* Random access: read only the chosen grid (and an instance's parent). */
        std::vector<std::pair<std::string, std::string>> names;
        for (const vdb_descriptor &d : scan.grids)
            names.emplace_back(d.name, d.type);
        const vdb_descriptor &d = scan.grids[vdb_choose(names, grid_name)];
        grid_type = d.type;
        if (!vdb_type_loadable(grid_type))
            throw vdb_failure(PBDR_ERROR_UNSUPPORTED, "grid '" + d.name + "' is a " + vdb_type_name(grid_type) +
                                                          " grid; expected float (or vec3s)");
        const uint64_t size = (uint64_t)st.st_size;
        vdb_check_grid(is, size, scan, d);
        openvdb::io::GridDescriptor gd;
        is.seekg(d.start, std::ios_base::beg);
        grid = reader.read_next(is, gd, true);
        if (gd.isInstance()) {
            for (const vdb_descriptor &p : scan.grids)
                if (p.unique_name == d.parent) {
                    if (p.type != d.type)
                        throw vdb_failure(PBDR_ERROR_PARSE, "corrupt file (grid '" + d.name +
                                                                "' is an instance of a grid of another type)");
                    vdb_check_grid(is, size, scan, p);
                    openvdb::io::GridDescriptor pgd;
                    is.seekg(p.start, std::ios_base::beg);
                    grid->setTree(reader.read_next(is, pgd, true)->baseTreePtr());
                    break;
                }
        }
    } else {
        /* A stream-written file (io::Stream): grids follow their descriptors
         * back to back, so read them all. */
        is.seekg(scan.grids_start - (std::streamoff)sizeof(int32_t), std::ios_base::beg);
        int32_t count = 0;
        is.read(reinterpret_cast<char *>(&count), sizeof count);
        std::vector<openvdb::io::GridDescriptor> gds;
        std::vector<openvdb::GridBase::Ptr> grids;
        vdb_archive_reader::grid_map by_name;
        std::vector<std::pair<std::string, std::string>> names;
        for (int32_t i = 0; i < count; i++) {
            gds.emplace_back();
            grids.push_back(reader.read_next(is, gds.back(), false));
            by_name[gds.back().uniqueName()] = grids.back();
            names.emplace_back(gds.back().gridName(), gds.back().gridType());
        }
        for (const openvdb::io::GridDescriptor &gd : gds)
            reader.connect(gd, by_name);
        const size_t i = vdb_choose(names, grid_name);
        grid = grids[i];
        grid_type = names[i].second;
        if (!vdb_type_loadable(grid_type))
            throw vdb_failure(PBDR_ERROR_UNSUPPORTED, "grid '" + names[i].first + "' is a " +
                                                          vdb_type_name(grid_type) + " grid; expected float (or vec3s)");
    }
    if (!grid)
        throw vdb_failure(PBDR_ERROR_PARSE, "cannot read the grid");
    if (!grid->transform().isLinear())
        throw vdb_failure(PBDR_ERROR_UNSUPPORTED, "grid '" + grid->getName() + "' has a non-affine (" +
                                                      grid->transform().mapType() + ") transform");
    return grid;
}

/* Frees a half-built grid unless released. */
struct grid_owner {
    grid *g;
    bool own = true;
    ~grid_owner()
    {
        if (own)
            host->grid_free(g);
    }
};

/* Copies a VDB grid's active values into g over the active bounding box.
 * Active tiles are expanded voxel by voxel. Inactive voxels inside the box read
 * as the background here, while OpenVDB's samplers read their stored values;
 * these are the background in fog volumes (and in anything grid_save_vdb
 * writes), but not in e.g. level sets, whose inactive interior is -background. */
template <class GridT> void grid_from_vdb(pbdr_context *ctx, const GridT &vg, grid *g)
{
    using V = vdb_value<typename GridT::ValueType>;
    const int channels = V::channels;
    float background[3] = {0.f, 0.f, 0.f};
    V::to_floats(vg.background(), background);
    for (int c = 0; c < channels; c++)
        if (!std::isfinite(background[c]))
            throw vdb_failure(PBDR_ERROR_NUMERIC, "grid '" + vg.getName() + "' has a non-finite background");

    const openvdb::CoordBBox box = vg.evalActiveVoxelBoundingBox();
    int origin[3] = {0, 0, 0}, res[3] = {1, 1, 1}; /* no active voxels: one background voxel */
    if (!box.empty()) {
        uint64_t voxels = 1;
        for (int a = 0; a < 3; a++) {
            const int64_t side = (int64_t)box.max()[a] - (int64_t)box.min()[a] + 1;
            if (side > GRID_MAX_SIDE)
                throw vdb_failure(PBDR_ERROR_LIMIT, "grid '" + vg.getName() + "' has an active extent of " +
                                                        std::to_string(side) + " voxels along an axis, more than " +
                                                        std::to_string(GRID_MAX_SIDE));
            voxels *= (uint64_t)side;
            origin[a] = box.min()[a];
            res[a] = (int)side;
        }
        if (voxels > (uint64_t)GRID_MAX_VOXELS)
            throw vdb_failure(PBDR_ERROR_LIMIT, "grid '" + vg.getName() + "' has an active extent of " +
                                                    std::to_string(voxels) + " voxels, more than " +
                                                    std::to_string((uint64_t)GRID_MAX_VOXELS));
    }
    const mat4 index_to_world = mat4_from_vdb(vg.transform());

    vdb_check(host->grid_create_empty(ctx, g, origin, res, channels, background, GRID_OUTSIDE_BACKGROUND));
    grid_owner owner{g};
    vdb_check(host->grid_set_transform(ctx, g, &index_to_world));

    /* Count the bricks the active values touch and allocate them at once:
     * growing brick by brick copies the storage again at every step. */
    {
        const size_t bx = (size_t)g->bricks[0], by = (size_t)g->bricks[1];
        std::vector<uint8_t> touched(bx * by * (size_t)g->bricks[2], 0);
        size_t bricks = 0;
        for (typename GridT::ValueOnCIter it = vg.cbeginValueOn(); it; ++it) {
            openvdb::CoordBBox b;
            it.getBoundingBox(b);
            int lo[3], hi[3];
            for (int a = 0; a < 3; a++)
                lo[a] = (b.min()[a] - origin[a]) / GRID_BRICK, hi[a] = (b.max()[a] - origin[a]) / GRID_BRICK;
            for (int k = lo[2]; k <= hi[2]; k++)
                for (int j = lo[1]; j <= hi[1]; j++)
                    for (int i = lo[0]; i <= hi[0]; i++) {
                        uint8_t &t = touched[(size_t)i + bx * ((size_t)j + by * (size_t)k)];
                        bricks += !t;
                        t = 1;
                    }
        }
        const double bytes = (double)bricks * GRID_BRICK_VOXELS * (double)channels * sizeof(float);
        if (bytes > (double)host->max_grid_bytes(ctx)) {
            char msg[256];
            snprintf(msg, sizeof msg,
                     "' expands to %zu bricks of 8^3 voxels (%.1f MB), more than the limit of %.1f MB "
                     "(pbdr_context_options.max_grid_bytes)",
                     bricks, bytes / 1048576.0, (double)host->max_grid_bytes(ctx) / 1048576.0);
            throw vdb_failure(PBDR_ERROR_LIMIT, "grid '" + vg.getName() + msg);
        }
        vdb_check(host->grid_reserve_bricks(ctx, g, bricks));
    }

    float v[3];
    for (typename GridT::ValueOnCIter it = vg.cbeginValueOn(); it; ++it) {
        V::to_floats(*it, v);
        for (int c = 0; c < channels; c++)
            if (!std::isfinite(v[c])) {
                const openvdb::Coord p = it.getCoord();
                throw vdb_failure(PBDR_ERROR_NUMERIC, "grid '" + vg.getName() + "' has a non-finite value at voxel (" +
                                                          std::to_string(p.x()) + ", " + std::to_string(p.y()) +
                                                          ", " + std::to_string(p.z()) + ")");
            }
        if (it.isVoxelValue()) {
            const openvdb::Coord p = it.getCoord();
            vdb_check(host->grid_set_voxel(ctx, g, p.x(), p.y(), p.z(), v));
            continue;
        }
        openvdb::CoordBBox tile;
        it.getBoundingBox(tile);
        tile.intersect(box); /* a no-op: the active box contains every active tile */
        const int lo[3] = {tile.min().x(), tile.min().y(), tile.min().z()};
        const int hi[3] = {tile.max().x(), tile.max().y(), tile.max().z()};
        vdb_check(host->grid_fill_box(ctx, g, lo, hi, v));
    }
    owner.own = false;
}

/* ---------------------------------------------------------------- writing */

/* Calls fn(i, j, k, offset) for every stored voxel of g (offset into
 * brick_data of its first channel), brick by brick. */
template <class F> void vdb_for_each_stored_voxel(const grid &g, F &&fn)
{
    for (int bz = 0; bz < g.bricks[2]; bz++)
        for (int by = 0; by < g.bricks[1]; by++)
            for (int bx = 0; bx < g.bricks[0]; bx++) {
                if (g.brick_index[bx + (size_t)g.bricks[0] * (by + (size_t)g.bricks[1] * bz)] < 0)
                    continue;
                const int x0 = bx * GRID_BRICK, y0 = by * GRID_BRICK, z0 = bz * GRID_BRICK;
                const int x1 = std::min(x0 + GRID_BRICK, g.res[0]), y1 = std::min(y0 + GRID_BRICK, g.res[1]),
                          z1 = std::min(z0 + GRID_BRICK, g.res[2]);
                for (int z = z0; z < z1; z++)
                    for (int y = y0; y < y1; y++)
                        for (int x = x0; x < x1; x++) {
                            const int i = g.origin[0] + x, j = g.origin[1] + y, k = g.origin[2] + z;
                            const int64_t off = host->grid_voxel_offset(&g, i, j, k);
                            if (off >= 0)
                                fn(i, j, k, off);
                        }
            }
}

/* Builds a VDB grid with one active voxel per stored voxel of g (values equal
 * to the background included, so the topology round-trips). */
template <class GridT> typename GridT::Ptr vdb_from_grid(const grid &g)
{
    using V = vdb_value<typename GridT::ValueType>;
    typename GridT::Ptr vg = GridT::create(V::from_floats(g.background));
    vg->setTransform(vdb_from_mat4(g.index_to_world));
    typename GridT::Accessor acc = vg->getAccessor();
    vdb_for_each_stored_voxel(g, [&](int i, int j, int k, int64_t off) {
        acc.setValue(openvdb::Coord(i, j, k), V::from_floats(g.brick_data + off));
    });
    return vg;
}

/* io::File::write opens its own std::ofstream and does not check it after
 * writing, so a full disk would go unnoticed. This gives Archive's stream
 * writer (protected) a stream we can check; the format is what File writes. */
struct vdb_checked_writer : openvdb::io::File {
    explicit vdb_checked_writer(const std::string &path) : openvdb::io::File(path) {}
    void write_to(std::ostream &os, const openvdb::GridCPtrVec &grids) const
    {
        openvdb::io::Archive::write(os, grids, /*seekable=*/true);
    }
};

/* The read-back check of test-support files (grid_vdb_write_test_file,
 * grid_vdb_write_variant), which hold what grid_save_vdb cannot write: the
 * file must pass the walk every load makes (media/vdb_scan.cpp), each grid
 * in full, except for layouts pbdr does not read (e.g. a frustum
 * transform, written on purpose). */
pbdr_status vdb_verify_structure(pbdr_context *ctx, const char *written, const char *path, void *user)
{
    (void)user;
    pbdr_status st = vdb_guard(ctx, written, PBDR_ERROR_PARSE, [&] {
        struct stat sb;
        if (stat(written, &sb) != 0)
            throw vdb_failure(PBDR_ERROR_IO, std::string("cannot open file: ") + strerror(errno));
        std::ifstream is(written, std::ios_base::in | std::ios_base::binary);
        is.exceptions(std::ios_base::failbit | std::ios_base::badbit);
        const vdb_scan scan = vdb_scan_file(is, (uint64_t)sb.st_size);
        for (const vdb_descriptor &d : scan.grids) {
            if (!scan.seekable)
                break; /* a stream file's grids were walked in full by the scan */
            try {
                vdb_check_grid(is, (uint64_t)sb.st_size, scan, d);
            } catch (const vdb_failure &e) {
                if (e.status != PBDR_ERROR_UNSUPPORTED)
                    throw;
                is.clear();
            }
        }
    });
    return st == PBDR_OK ? st : host->atomic_file_verify_failed(ctx, written, path, st);
}

/* Writes path through a temporary file in the same folder (created by
 * atomic_file_open, so it shares the .tmp naming of every other output).
 * write(std::ostream &) produces the bytes into memory (OpenVDB seeks back
 * to fill in grid offsets, which atomic_file's checked fp cannot do), from
 * where they go through af.fp, so that atomic_file checks every byte;
 * atomic_file_commit_verified then runs verify on the file (the structural
 * walk when none is given) and renames it onto path. On failure the
 * temporary file is removed. */
template <class W>
void vdb_write_atomic(pbdr_context *ctx, const char *path, W &&write, atomic_file_verify_fn verify = nullptr,
                      void *user = nullptr)
{
    atomic_file af;
    vdb_check(host->atomic_file_open(ctx, path, &af));
    try {
        std::stringstream ss(std::ios_base::in | std::ios_base::out | std::ios_base::binary);
        write(ss);
        if (!ss)
            throw vdb_failure(PBDR_ERROR_IO, "cannot write the file");
        ss.seekg(0, std::ios_base::beg);
        std::vector<char> block((size_t)1 << 20);
        while (ss) {
            ss.read(block.data(), (std::streamsize)block.size());
            const size_t n = (size_t)ss.gcount();
            if (n && fwrite(block.data(), 1, n, af.fp) != n)
                throw vdb_failure(PBDR_ERROR_IO, std::string("cannot write temporary file ") + af.temp_path);
        }
    } catch (...) {
        host->atomic_file_abort(&af);
        throw;
    }
    vdb_check(host->atomic_file_commit_verified(ctx, &af, verify ? verify : vdb_verify_structure, user));
}

void vdb_write_grids(pbdr_context *ctx, const char *path, const openvdb::GridCPtrVec &grids,
                     atomic_file_verify_fn verify = nullptr, void *user = nullptr)
{
    vdb_checked_writer writer(path);
    vdb_write_atomic(ctx, path, [&](std::ostream &os) { writer.write_to(os, grids); }, verify, user);
}

/* What grid_save_vdb meant to write: g as the grid called name. */
struct vdb_written {
    const grid *g;
    const std::string *name;
};

[[noreturn]] void vdb_read_back_differs(const std::string &what)
{
    throw vdb_failure(PBDR_ERROR_IO, "read-back check failed: " + what + "; nothing was put in place");
}

/* The grid read back against the one meant: name, background, transform
 * (to 1e-12: OpenVDB's AffineMap is written exactly but can come back an
 * ulp off, e.g. 0.2 as 0.20000000000000004), the active voxels exactly the
 * stored ones, and every value bit for bit. */
template <class GridT> void vdb_compare_written(const GridT &back, const grid &g, const std::string &name)
{
    using V = vdb_value<typename GridT::ValueType>;
    const int channels = V::channels;
    if (back.getName() != name)
        vdb_read_back_differs("the grid is named '" + back.getName() + "', not '" + name + "'");
    float v[3] = {0, 0, 0};
    V::to_floats(back.background(), v);
    if (memcmp(v, g.background, (size_t)channels * sizeof(float)) != 0)
        vdb_read_back_differs("the background differs from what was written");
    const mat4 m = mat4_from_vdb(back.transform());
    for (int e = 0; e < 16; e++) {
        const double a = m.m[e], b = g.index_to_world.m[e];
        if (!(std::fabs(a - b) <= 1e-12 * std::max(1.0, std::max(std::fabs(a), std::fabs(b)))))
            vdb_read_back_differs("the index-to-world transform differs from what was written");
    }
    typename GridT::ConstAccessor acc = back.getConstAccessor();
    uint64_t stored = 0;
    vdb_for_each_stored_voxel(g, [&](int i, int j, int k, int64_t off) {
        const openvdb::Coord c(i, j, k);
        stored++;
        V::to_floats(acc.getValue(c), v);
        if (!acc.isValueOn(c) || memcmp(v, g.brick_data + off, (size_t)channels * sizeof(float)) != 0) {
            char msg[256];
            snprintf(msg, sizeof msg, "voxel (%d, %d, %d) reads as %s%.9g, %.9g was written", i, j, k,
                     acc.isValueOn(c) ? "" : "inactive ", (double)v[0], (double)g.brick_data[off]);
            vdb_read_back_differs(msg);
        }
    });
    if ((uint64_t)back.activeVoxelCount() != stored)
        vdb_read_back_differs("the file has " + std::to_string(back.activeVoxelCount()) + " active voxels, " +
                              std::to_string(stored) + " were written");
}

/* grid_save_vdb's read-back check: the file is read the way every load
 * reads it (vdb_scan's walk, then OpenVDB) and compared with the grid. */
pbdr_status vdb_verify_grid(pbdr_context *ctx, const char *written, const char *path, void *user)
{
    const vdb_written *w = (const vdb_written *)user;
    openvdb::GridBase::Ptr base;
    pbdr_status st =
        vdb_guard(ctx, written, PBDR_ERROR_PARSE, [&] { base = vdb_read_grid(written, w->name->c_str()); });
    if (st != PBDR_OK)
        return host->atomic_file_verify_failed(ctx, written, path, st);
    return vdb_guard(ctx, path, PBDR_ERROR_IO, [&] {
        if (w->g->channels == 1) {
            openvdb::FloatGrid::Ptr fg = openvdb::gridPtrCast<openvdb::FloatGrid>(base);
            if (!fg)
                vdb_read_back_differs("the grid is not a float grid");
            vdb_compare_written(*fg, *w->g, *w->name);
        } else {
            openvdb::Vec3SGrid::Ptr vg = openvdb::gridPtrCast<openvdb::Vec3SGrid>(base);
            if (!vg)
                vdb_read_back_differs("the grid is not a vec3s grid");
            vdb_compare_written(*vg, *w->g, *w->name);
        }
    });
}

} // namespace

/* ------------------------------------------------------------ C interface */

static pbdr_status vdb_load(pbdr_context *ctx, const char *path, const char *grid_name, grid *g)
{
    if (!path || !g)
        return host->fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "grid_load_vdb: path and grid are required");
    memset(g, 0, sizeof *g);
    return vdb_guard(ctx, path, PBDR_ERROR_PARSE, [&] {
        openvdb::GridBase::Ptr base = vdb_read_grid(path, grid_name);
        if (openvdb::FloatGrid::Ptr fg = openvdb::gridPtrCast<openvdb::FloatGrid>(base))
            grid_from_vdb(ctx, *fg, g);
        else if (openvdb::Vec3SGrid::Ptr vg = openvdb::gridPtrCast<openvdb::Vec3SGrid>(base))
            grid_from_vdb(ctx, *vg, g);
        else
            throw vdb_failure(PBDR_ERROR_UNSUPPORTED, "grid '" + base->getName() + "' is a " + vdb_type_name(*base) +
                                                          " grid; expected float");
    });
}

static pbdr_status vdb_save(pbdr_context *ctx, const char *path, const char *grid_name, const grid *g)
{
    if (!path || !g)
        return host->fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "grid_save_vdb: path and grid are required");
    if (g->channels != 1 && g->channels != 3)
        return host->fail(ctx, PBDR_ERROR_UNSUPPORTED, "%s: a grid of %d channels cannot be written as VDB (1 or 3)",
                         path, g->channels);
    const std::string name = grid_name && grid_name[0] ? grid_name : "density";
    return vdb_guard(ctx, path, PBDR_ERROR_IO, [&] {
        vdb_init();
        openvdb::GridBase::Ptr vg;
        if (g->channels == 1) {
            openvdb::FloatGrid::Ptr fg = vdb_from_grid<openvdb::FloatGrid>(*g);
            if (g->background[0] == 0.f)
                fg->setGridClass(openvdb::GRID_FOG_VOLUME); /* density-like: zero outside */
            vg = fg;
        } else {
            vg = vdb_from_grid<openvdb::Vec3SGrid>(*g);
        }
        vg->setName(name);
        vdb_written w{g, &name};
        vdb_write_grids(ctx, path, openvdb::GridCPtrVec{vg}, vdb_verify_grid, &w);
    });
}

/* out receives one value per point for a float grid, three (interleaved) for
 * a vec3s grid. */
static pbdr_status vdb_reference_sample(pbdr_context *ctx, const char *path, const char *grid_name,
                                        const float *points_xyz, size_t n, float *out)
{
    if (!path || (n && (!points_xyz || !out)))
        return host->fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "grid_vdb_reference_sample: missing argument");
    return vdb_guard(ctx, path, PBDR_ERROR_PARSE, [&] {
        openvdb::GridBase::Ptr base = vdb_read_grid(path, grid_name);
        if (openvdb::FloatGrid::Ptr fg = openvdb::gridPtrCast<openvdb::FloatGrid>(base)) {
            openvdb::tools::GridSampler<openvdb::FloatGrid, openvdb::tools::BoxSampler> s(*fg);
            for (size_t i = 0; i < n; i++) {
                const float *p = points_xyz + 3 * i;
                out[i] = s.wsSample(openvdb::Vec3d(p[0], p[1], p[2]));
            }
        } else if (openvdb::Vec3SGrid::Ptr vg = openvdb::gridPtrCast<openvdb::Vec3SGrid>(base)) {
            openvdb::tools::GridSampler<openvdb::Vec3SGrid, openvdb::tools::BoxSampler> s(*vg);
            for (size_t i = 0; i < n; i++) {
                const float *p = points_xyz + 3 * i;
                vdb_value<openvdb::Vec3s>::to_floats(s.wsSample(openvdb::Vec3d(p[0], p[1], p[2])), out + 3 * i);
            }
        } else {
            throw vdb_failure(PBDR_ERROR_UNSUPPORTED, "grid '" + base->getName() + "' is a " + vdb_type_name(*base) +
                                                          " grid; expected float");
        }
    });
}

/* Test support (media/vdb_module.h: grid_vdb_write_test_file): writes a .vdb
 * file the C tests cannot build through grid_save_vdb.
 *   "double"     one DoubleGrid "density"
 *   "int"        one Int32Grid "density"
 *   "two_float"  FloatGrids "a" and "b" (no "density")
 *   "one_float"  a single FloatGrid "smoke" (the default-name fallback)
 *   "stream"     FloatGrids "density" and "b" written by io::Stream (no grid offsets)
 *   "tiles"      FloatGrid "density": active tiles from fill() plus voxels
 *   "half"       FloatGrid "density" stored as 16-bit half floats
 *   "nan"        FloatGrid "density" with a NaN voxel
 *   "huge"       FloatGrid "density" with two voxels 100000 apart
 *   "frustum"    FloatGrid "density" with a frustum (non-affine) transform */
static pbdr_status vdb_write_test_file(pbdr_context *ctx, const char *path, const char *kind)
{
    return vdb_guard(ctx, path, PBDR_ERROR_IO, [&] {
        vdb_init();
        const std::string k = kind ? kind : "";
        openvdb::GridCPtrVec grids;
        if (k == "double") {
            openvdb::DoubleGrid::Ptr g = openvdb::DoubleGrid::create(0.0);
            g->tree().setValue(openvdb::Coord(1, 2, 3), 1.5);
            g->setName("density");
            grids.push_back(g);
        } else if (k == "int") {
            openvdb::Int32Grid::Ptr g = openvdb::Int32Grid::create(0);
            g->tree().setValue(openvdb::Coord(1, 2, 3), 7);
            g->setName("density");
            grids.push_back(g);
        } else if (k == "two_float" || k == "one_float" || k == "stream") {
            const char *names[2] = {k == "one_float" ? "smoke" : (k == "stream" ? "density" : "a"), "b"};
            for (int i = 0; i < (k == "one_float" ? 1 : 2); i++) {
                openvdb::FloatGrid::Ptr g = openvdb::FloatGrid::create(0.f);
                g->tree().setValue(openvdb::Coord(i, 0, 0), 1.f + (float)i);
                g->setName(names[i]);
                grids.push_back(g);
            }
        } else if (k == "tiles") {
            openvdb::FloatGrid::Ptr g = openvdb::FloatGrid::create(0.25f);
            /* 16^3 aligned on leaf boundaries: stored as active tiles, not voxels */
            g->fill(openvdb::CoordBBox(openvdb::Coord(-16, -8, 0), openvdb::Coord(-1, 7, 15)), 2.f, true);
            g->tree().setValue(openvdb::Coord(3, 4, 5), 5.f);
            g->tree().setValue(openvdb::Coord(-20, -9, 17), -1.f);
            g->setTransform(openvdb::math::Transform::createLinearTransform(0.1));
            g->setName("density");
            grids.push_back(g);
        } else if (k == "half") {
            openvdb::FloatGrid::Ptr g = openvdb::FloatGrid::create(0.f);
            g->tree().setValue(openvdb::Coord(-3, 0, 2), 0.5f);
            g->tree().setValue(openvdb::Coord(4, 1, 2), 1.f / 3.f); /* 0.333251953125 as a half */
            g->setSaveFloatAsHalf(true);
            g->setName("density");
            grids.push_back(g);
        } else if (k == "nan") {
            openvdb::FloatGrid::Ptr g = openvdb::FloatGrid::create(0.f);
            g->tree().setValue(openvdb::Coord(0, 0, 0), 1.f);
            g->tree().setValue(openvdb::Coord(1, 0, 0), std::nanf(""));
            g->setName("density");
            grids.push_back(g);
        } else if (k == "huge") {
            openvdb::FloatGrid::Ptr g = openvdb::FloatGrid::create(0.f);
            g->tree().setValue(openvdb::Coord(0, 0, 0), 1.f);
            g->tree().setValue(openvdb::Coord(100000, 0, 0), 1.f);
            g->setName("density");
            grids.push_back(g);
        } else if (k == "frustum") {
            openvdb::FloatGrid::Ptr g = openvdb::FloatGrid::create(0.f);
            g->tree().setValue(openvdb::Coord(1, 1, 1), 1.f);
            g->setTransform(openvdb::math::Transform::createFrustumTransform(
                openvdb::BBoxd(openvdb::Vec3d(0, 0, 0), openvdb::Vec3d(10, 10, 10)), 0.5, 2.0));
            g->setName("density");
            grids.push_back(g);
        } else {
            throw vdb_failure(PBDR_ERROR_INVALID_ARGUMENT, "unknown test file kind '" + k + "'");
        }
        if (k == "stream") /* no grid offsets: read sequentially */
            vdb_write_atomic(ctx, path, [&](std::ostream &os) { openvdb::io::Stream(os).write(grids); });
        else
            vdb_write_grids(ctx, path, grids);
    });
}

/* ------------------------------------------------- test support: variants */

namespace {

/* The files every OpenVDB writer setting produces, for the walk's acceptance
 * test (tests/test_vdb.c). Variant v in [0, vdb_variant_count):
 *   v < 48:  compression (v % 6: none, zip, blosc, active-mask, zip+mask,
 *            blosc+mask), half floats ((v / 6) % 2), vec3s instead of float
 *            ((v / 12) % 2), a small tree ((v / 24) % 2: three leaves instead
 *            of the full set), and a transform (v % 7: every linear map);
 *   48:      "density" an instance of grid "base" (shared tree);
 *   49:      a stream-written file (no offsets) holding a half double, an
 *            int32 and a half vec3s grid before the float "density" (other
 *            value types would cost this file a minute of compile time each
 *            under ASan; the walk treats them alike by size).
 * The full tree has two root children, active voxels in a 16^3 block, an
 * active tile in a level-1 node, inactive tiles at levels 2 and 3, and leaves
 * whose inactive voxels hold the background only, -background, one other value,
 * two other values and many values (every node flag of the active-mask coder). */
const int vdb_variant_count = 50;

template <class V> V vdb_make_value(float x)
{
    const float f[3] = {x, 2.f * x - 0.25f, -x};
    return vdb_value<V>::from_floats(f);
}

template <class GridT> typename GridT::Ptr vdb_variant_tree(bool small)
{
    using V = typename GridT::ValueType;
    const float bg = 0.5f;
    typename GridT::Ptr g = GridT::create(vdb_make_value<V>(bg));
    typename GridT::Accessor acc = g->getAccessor();
    const int lo = small ? 0 : -6, hi = small ? 8 : 10;
    for (int i = lo; i < hi; i++)
        for (int j = lo; j < hi; j++)
            for (int k = lo; k < hi; k++)
                if ((i * 7 + j * 3 + k) % 5 != 0)
                    acc.setValue(openvdb::Coord(i, j, k), vdb_make_value<V>(0.1f * (float)i + 0.37f * std::sin(0.3f * (float)(j * k))));
    /* Leaves along +x, each with a few active voxels and differing inactive values. */
    const int leaves = small ? 2 : 5;
    for (int l = 0; l < leaves; l++) {
        const int x0 = 16 + 8 * l;
        for (int n = 0; n < 512; n++) {
            const openvdb::Coord c(x0 + (n & 7), (n >> 3) & 7, n >> 6);
            if (n % 9 == 0) {
                acc.setValue(c, vdb_make_value<V>(1.f + 0.01f * (float)n));
            } else {
                float off = bg;
                if (l == 1)
                    off = (n % 2) ? -bg : bg;
                else if (l == 2)
                    off = 0.25f;
                else if (l == 3)
                    off = (n % 2) ? 0.25f : 0.75f;
                else if (l == 4)
                    off = 0.001f * (float)n;
                acc.setValueOff(c, vdb_make_value<V>(off));
            }
        }
    }
    if (!small) {
        acc.setValue(openvdb::Coord(-4100, 1, 2), vdb_make_value<V>(3.f)); /* a second root child */
        g->tree().addTile(1, openvdb::Coord(40, 40, 40), vdb_make_value<V>(0.75f), true);
        g->tree().addTile(2, openvdb::Coord(256, 0, 0), vdb_make_value<V>(0.125f), false);
        g->tree().addTile(3, openvdb::Coord(8192, 0, 0), vdb_make_value<V>(-0.125f), false);
    }
    return g;
}

openvdb::math::Transform::Ptr vdb_variant_transform(int which)
{
    namespace m = openvdb::math;
    m::MapBase::Ptr map;
    switch (which) {
    case 0: map.reset(new m::ScaleMap(openvdb::Vec3d(0.1, 0.2, 0.3))); break;
    case 1: map.reset(new m::UniformScaleMap(0.05)); break;
    case 2: map.reset(new m::TranslationMap(openvdb::Vec3d(1, -2, 3))); break;
    case 3: map.reset(new m::ScaleTranslateMap(openvdb::Vec3d(0.1, 0.1, 0.2), openvdb::Vec3d(1, 2, 3))); break;
    case 4: map.reset(new m::UniformScaleTranslateMap(0.1, openvdb::Vec3d(-1, 0, 1))); break;
    case 5: map.reset(new m::UnitaryMap(openvdb::Vec3d(1, 1, 0), 0.7)); break;
    default: {
        openvdb::Mat4d a = openvdb::Mat4d::identity();
        a.setToRotation(openvdb::Vec3d(0, 0, 1), 0.3);
        a.preScale(openvdb::Vec3d(0.1, 0.2, 0.1));
        a.setTranslation(openvdb::Vec3d(0.5, 0.25, -1));
        map.reset(new m::AffineMap(a));
    }
    }
    return openvdb::math::Transform::Ptr(new openvdb::math::Transform(map));
}

} // namespace

static int vdb_variants(void)
{
    return vdb_variant_count;
}

static pbdr_status vdb_write_variant(pbdr_context *ctx, const char *path, int v)
{
    return vdb_guard(ctx, path, PBDR_ERROR_IO, [&] {
        vdb_init();
        namespace io = openvdb::io;
        if (v < 0 || v >= vdb_variant_count)
            throw vdb_failure(PBDR_ERROR_INVALID_ARGUMENT, "no variant " + std::to_string(v));
        openvdb::GridPtrVec grids;
        uint32_t compression = io::COMPRESS_BLOSC | io::COMPRESS_ACTIVE_MASK;
        if (v < 48) {
            const uint32_t comps[6] = {io::COMPRESS_NONE,         io::COMPRESS_ZIP,
                                       io::COMPRESS_BLOSC,        io::COMPRESS_ACTIVE_MASK,
                                       io::COMPRESS_ZIP | io::COMPRESS_ACTIVE_MASK,
                                       io::COMPRESS_BLOSC | io::COMPRESS_ACTIVE_MASK};
            compression = comps[v % 6];
            const bool half = (v / 6) % 2, vec3 = (v / 12) % 2, small = (v / 24) % 2;
            openvdb::GridBase::Ptr g;
            if (vec3)
                g = vdb_variant_tree<openvdb::Vec3SGrid>(small);
            else
                g = vdb_variant_tree<openvdb::FloatGrid>(small);
            g->setSaveFloatAsHalf(half);
            g->setTransform(vdb_variant_transform(v % 7));
            g->setName("density");
            grids.push_back(g);
        } else if (v == 48) {
            openvdb::FloatGrid::Ptr base = vdb_variant_tree<openvdb::FloatGrid>(true);
            base->setName("base");
            openvdb::FloatGrid::Ptr inst = base->copy(); /* shares the tree */
            inst->setName("density");
            inst->setTransform(vdb_variant_transform(3));
            grids.push_back(base);
            grids.push_back(inst);
        } else {
            openvdb::DoubleGrid::Ptr d = openvdb::DoubleGrid::create(0.5);
            d->tree().setValue(openvdb::Coord(1, 2, 3), 1.5);
            openvdb::Int32Grid::Ptr i = openvdb::Int32Grid::create(0);
            i->tree().setValue(openvdb::Coord(-1, 2, 3), 7);
            d->setSaveFloatAsHalf(true);
            openvdb::Vec3SGrid::Ptr vs = openvdb::Vec3SGrid::create(openvdb::Vec3s(0, 1, 0));
            vs->tree().setValue(openvdb::Coord(0, 0, 0), openvdb::Vec3s(1, 2, 3));
            vs->setSaveFloatAsHalf(true);
            openvdb::FloatGrid::Ptr f = vdb_variant_tree<openvdb::FloatGrid>(true);
            d->setName("d"), i->setName("i"), vs->setName("vs");
            f->setName("density");
            grids = {d, i, vs, f};
        }
        openvdb::GridCPtrVec cgrids(grids.begin(), grids.end());
        if (v == 49) {
            vdb_write_atomic(ctx, path, [&](std::ostream &os) {
                openvdb::io::Stream s(os);
                s.setCompression(compression);
                s.write(cgrids);
            });
        } else {
            vdb_checked_writer writer(path);
            writer.setCompression(compression);
            vdb_write_atomic(ctx, path, [&](std::ostream &os) { writer.write_to(os, cgrids); });
        }
    });
}

/* OpenVDB's own reading of grid `name` (io::File, or io::Stream for a file
 * without grid offsets; no pbdr walk): its active voxels, tiles expanded, as
 * malloc'ed arrays of n (i, j, k) triples and n * channels floats. */
static pbdr_status vdb_openvdb_active(pbdr_context *ctx, const char *path, const char *name, size_t *n,
                                      int **ijk, float **values, int *channels)
{
    *n = 0, *ijk = NULL, *values = NULL, *channels = 0;
    return vdb_guard(ctx, path, PBDR_ERROR_PARSE, [&] {
        vdb_init();
        openvdb::GridBase::Ptr base;
        {
            openvdb::io::File f(path);
            f.open(/*delayLoad=*/false);
            if (f.hasGrid(name)) {
                base = f.readGrid(name);
            }
            f.close();
        }
        if (!base) {
            std::ifstream is(path, std::ios_base::binary);
            openvdb::io::Stream s(is);
            for (const openvdb::GridBase::Ptr &g : *s.getGrids())
                if (g->getName() == name)
                    base = g;
        }
        if (!base)
            throw vdb_failure(PBDR_ERROR_INVALID_ARGUMENT, std::string("no grid ") + name);
        std::vector<int> c;
        std::vector<float> vals;
        auto collect = [&](const auto &grid) {
            using V = typename std::decay<decltype(grid)>::type::ValueType;
            *channels = vdb_value<V>::channels;
            for (auto it = grid.cbeginValueOn(); it; ++it) {
                openvdb::CoordBBox bb;
                it.getBoundingBox(bb);
                float f[3];
                vdb_value<V>::to_floats(*it, f);
                for (auto p = bb.begin(); p; ++p) {
                    c.insert(c.end(), {(*p)[0], (*p)[1], (*p)[2]});
                    vals.insert(vals.end(), f, f + vdb_value<V>::channels);
                }
            }
        };
        if (openvdb::FloatGrid::Ptr fg = openvdb::gridPtrCast<openvdb::FloatGrid>(base))
            collect(*fg);
        else if (openvdb::Vec3SGrid::Ptr vg = openvdb::gridPtrCast<openvdb::Vec3SGrid>(base))
            collect(*vg);
        else
            throw vdb_failure(PBDR_ERROR_UNSUPPORTED, "not a float or vec3s grid");
        *ijk = (int *)malloc(c.size() * sizeof(int) + 1);
        *values = (float *)malloc(vals.size() * sizeof(float) + 1);
        if (!*ijk || !*values) {
            free(*ijk), free(*values);
            *ijk = NULL, *values = NULL;
            throw std::bad_alloc();
        }
        memcpy(*ijk, c.data(), c.size() * sizeof(int));
        memcpy(*values, vals.data(), vals.size() * sizeof(float));
        *n = c.size() / 3;
    });
}

/* ------------------------------------------------------- the module's entry */

/* media/vdb_module.h. Exported from pbdr-vdb.so (media/vdb_module.map), the
 * module's one dynamic symbol. */
extern "C" __attribute__((visibility("default"))) const vdb_module *pbdr_vdb_module_open(const vdb_host *h, char *why,
                                                                                         size_t why_size)
{
    if (!h || h->abi != VDB_MODULE_ABI || h->pbdr_version != PBDR_VERSION || h->grid_size != sizeof(grid) ||
        h->atomic_file_size != sizeof(atomic_file)) {
        snprintf(why, why_size, "the module is from another pbdr build (interface %d, pbdr %d; libpbdr has %d, %d)",
                 VDB_MODULE_ABI, PBDR_VERSION, h ? h->abi : 0, h ? h->pbdr_version : 0);
        return nullptr;
    }
    host = h;
    /* in the order of vdb_module's members */
    static const vdb_module table = {VDB_MODULE_ABI,      vdb_load,     vdb_save,          vdb_reference_sample,
                                     vdb_write_test_file, vdb_variants, vdb_write_variant, vdb_openvdb_active};
    return &table;
}
