/* OpenVDB .vdb files <-> pbdr sparse grids: the project's only C++ unit.
 *
 * Everything here is reached through the extern "C" functions of
 * media/grid_io.h (plus one test-support writer at the end). No C++
 * exception crosses that boundary: each entry point runs its body inside
 * vdb_guard, which turns OpenVDB, standard-library and unknown exceptions
 * into a pbdr_status whose message names the file.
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
#include <string.h>
#include <sys/stat.h>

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
#include "core/context.h"
#include "core/fileio.h"
#include "media/grid.h"
#include "media/grid_io.h"
}

namespace {

/* A failure detected by this file, carrying its pbdr status; caught by
 * vdb_guard and reported as "<path>: <message>". */
struct vdb_failure : std::runtime_error {
    pbdr_status status;
    vdb_failure(pbdr_status st, const std::string &msg) : std::runtime_error(msg), status(st) {}
};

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
 * registries; it is idempotent but not documented as safe to race. */
void vdb_init()
{
    static std::once_flag once;
    std::call_once(once, [] { openvdb::initialize(); });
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
        pbdr_error_prefix(ctx, "%s", p);
        return e.status;
    } catch (const vdb_failure &e) {
        return pbdr_fail(ctx, e.status, "%s: %s", p, e.what());
    } catch (const openvdb::KeyError &e) {
        /* Raised for grid, map or metadata types this OpenVDB build does not know. */
        return pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED, "%s: OpenVDB: %s", p, e.what());
    } catch (const openvdb::Exception &e) {
        return pbdr_fail(ctx, openvdb_status, "%s: OpenVDB: %s", p, e.what());
    } catch (const std::ios_base::failure &) {
        /* the reading stream has exceptions on: a short read */
        return pbdr_fail(ctx, openvdb_status, "%s: truncated or corrupt file (read past the end)", p);
    } catch (const std::bad_alloc &) {
        /* OpenVDB allocates the block sizes a file announces before reading
         * them (io::bloscFromStream), so a corrupt file lands here too. */
        if (openvdb_status == PBDR_ERROR_PARSE)
            return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY,
                             "%s: out of memory while OpenVDB decoded the file (a corrupt block size?)", p);
        return pbdr_fail(ctx, PBDR_ERROR_OUT_OF_MEMORY, "%s: out of memory", p);
    } catch (const std::exception &e) {
        /* e.g. std::length_error from a corrupt length OpenVDB trusted */
        return pbdr_fail(ctx, openvdb_status, "%s: %s", p, e.what());
    } catch (...) {
        return pbdr_fail(ctx, PBDR_ERROR_INTERNAL, "%s: unknown C++ exception", p);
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

/* OpenVDB's readers do not check their stream: a short read leaves its
 * variable as it was and carries on, so a truncated file "loads" with no
 * grids, or with a garbage string length that allocates gigabytes. Before
 * OpenVDB sees a file, vdb_scan walks its header, file metadata and grid
 * descriptors (and each grid's metadata and map name) with every length
 * checked against the bytes left, and checks that each grid's stored extent
 * [grid_pos, end_pos) lies inside the file. The grid itself is then read by
 * OpenVDB from a stream that throws on any short read. */

struct vdb_descriptor {
    std::string unique_name, name, type, parent;
    std::streamoff start;                /* where the descriptor begins */
    int64_t grid_pos, block_pos, end_pos;
};

struct vdb_scan {
    uint32_t version = 0;
    bool seekable = false;               /* written by io::File (with grid offsets) */
    std::streamoff grids_start = 0;      /* first descriptor */
    std::vector<vdb_descriptor> grids;   /* only when seekable */
};

class vdb_bounded_reader {
public:
    vdb_bounded_reader(std::istream &is, uint64_t size) : is_(is), size_(size) {}
    uint64_t pos() { return (uint64_t)is_.tellg(); }
    void need(uint64_t n, const char *what)
    {
        const uint64_t p = pos();
        if (p > size_ || n > size_ - p)
            throw vdb_failure(PBDR_ERROR_PARSE, std::string("truncated or corrupt file (") + what + " at byte " +
                                                    std::to_string(p) + ")");
    }
    template <class T> T pod(const char *what)
    {
        need(sizeof(T), what);
        T v;
        is_.read(reinterpret_cast<char *>(&v), sizeof v);
        return v;
    }
    std::string str(const char *what, uint32_t max_len)
    {
        const uint32_t n = pod<uint32_t>(what);
        if (n > max_len)
            throw vdb_failure(PBDR_ERROR_PARSE, std::string("corrupt file (") + what + " of " + std::to_string(n) +
                                                    " bytes)");
        need(n, what);
        std::string s(n, '\0');
        if (n)
            is_.read(&s[0], n);
        return s;
    }
    void skip(uint64_t n, const char *what)
    {
        need(n, what);
        is_.seekg((std::streamoff)n, std::ios_base::cur);
    }
    void seek(int64_t p) { is_.seekg((std::streamoff)p, std::ios_base::beg); }

private:
    std::istream &is_;
    uint64_t size_;
};

const uint32_t vdb_max_name = 1u << 16;

/* MetaMap::readMeta's layout: count, then (name, type name, byte count, bytes). */
void vdb_scan_meta_map(vdb_bounded_reader &r)
{
    const uint32_t count = r.pod<uint32_t>("metadata count");
    for (uint32_t i = 0; i < count; i++) { /* each entry consumes >= 12 bytes: bounded by the file */
        r.str("metadata name", vdb_max_name);
        r.str("metadata type", vdb_max_name);
        r.skip(r.pod<uint32_t>("metadata size"), "metadata value");
    }
}

vdb_scan vdb_scan_file(std::istream &is, uint64_t size)
{
    vdb_bounded_reader r(is, size);
    vdb_scan scan;
    if (size < 8 || r.pod<int64_t>("magic") != openvdb::OPENVDB_MAGIC)
        throw vdb_failure(PBDR_ERROR_PARSE, "not a VDB file");
    scan.version = r.pod<uint32_t>("file version");
    if (scan.version < openvdb::OPENVDB_FILE_VERSION_NODE_MASK_COMPRESSION ||
        scan.version > openvdb::OPENVDB_FILE_VERSION)
        throw vdb_failure(PBDR_ERROR_UNSUPPORTED, "VDB file format version " + std::to_string(scan.version) +
                                                      " (this OpenVDB reads 222 to " +
                                                      std::to_string(openvdb::OPENVDB_FILE_VERSION) + ")");
    r.skip(8, "library version");
    scan.seekable = r.pod<char>("grid offset flag") != 0;
    r.skip(36, "uuid");
    vdb_scan_meta_map(r);
    const int32_t count = r.pod<int32_t>("grid count");
    if (count < 0)
        throw vdb_failure(PBDR_ERROR_PARSE, "corrupt file (negative grid count)");
    scan.grids_start = (std::streamoff)r.pos();
    if (!scan.seekable)
        return scan;
    for (int32_t i = 0; i < count; i++) {
        vdb_descriptor d;
        d.start = (std::streamoff)r.pos();
        d.unique_name = r.str("grid name", vdb_max_name);
        d.name = openvdb::io::GridDescriptor::stripSuffix(d.unique_name);
        d.type = r.str("grid type", vdb_max_name);
        const std::string half = "_HalfFloat";
        if (d.type.size() > half.size() && d.type.compare(d.type.size() - half.size(), half.size(), half) == 0)
            d.type.resize(d.type.size() - half.size());
        d.parent = r.str("instance parent", vdb_max_name);
        d.grid_pos = r.pod<int64_t>("grid offset");
        d.block_pos = r.pod<int64_t>("grid offset");
        d.end_pos = r.pod<int64_t>("grid offset");
        if (d.grid_pos != (int64_t)r.pos() || d.block_pos < d.grid_pos || d.end_pos < d.block_pos ||
            (uint64_t)d.end_pos > size)
            throw vdb_failure(PBDR_ERROR_PARSE, "truncated or corrupt file (grid '" + d.name + "' spans bytes " +
                                                    std::to_string(d.grid_pos) + " to " + std::to_string(d.end_pos) +
                                                    " of " + std::to_string(size) + ")");
        r.skip(4, "grid compression");
        vdb_scan_meta_map(r);
        r.str("map type", 256);
        r.seek(d.end_pos);
        scan.grids.push_back(d);
    }
    return scan;
}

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
        openvdb::io::GridDescriptor gd;
        is.seekg(d.start, std::ios_base::beg);
        grid = reader.read_next(is, gd, true);
        if (gd.isInstance()) {
            for (const vdb_descriptor &p : scan.grids)
                if (p.unique_name == d.parent) {
                    openvdb::io::GridDescriptor pgd;
                    is.seekg(p.start, std::ios_base::beg);
                    grid->setTree(reader.read_next(is, pgd, true)->baseTreePtr());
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
            grid_free(g);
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

    vdb_check(grid_create_empty(ctx, g, origin, res, channels, background, GRID_OUTSIDE_BACKGROUND));
    grid_owner owner{g};
    vdb_check(grid_set_transform(ctx, g, &index_to_world));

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
            vdb_check(grid_set_voxel(ctx, g, p.x(), p.y(), p.z(), v));
            continue;
        }
        openvdb::CoordBBox tile;
        it.getBoundingBox(tile);
        tile.intersect(box); /* a no-op: the active box contains every active tile */
        for (int k = tile.min().z(); k <= tile.max().z(); k++)
            for (int j = tile.min().y(); j <= tile.max().y(); j++)
                for (int i = tile.min().x(); i <= tile.max().x(); i++)
                    vdb_check(grid_set_voxel(ctx, g, i, j, k, v));
    }
    owner.own = false;
}

/* ---------------------------------------------------------------- writing */

/* Builds a VDB grid with one active voxel per stored voxel of g (values equal
 * to the background included, so the topology round-trips). */
template <class GridT> typename GridT::Ptr vdb_from_grid(const grid &g)
{
    using V = vdb_value<typename GridT::ValueType>;
    typename GridT::Ptr vg = GridT::create(V::from_floats(g.background));
    vg->setTransform(vdb_from_mat4(g.index_to_world));
    typename GridT::Accessor acc = vg->getAccessor();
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
                            const int64_t off = grid_voxel_offset(&g, i, j, k);
                            if (off >= 0)
                                acc.setValue(openvdb::Coord(i, j, k), V::from_floats(g.brick_data + off));
                        }
            }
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

/* Writes path through a temporary file in the same folder (created by
 * atomic_file_open, so it shares the .tmp naming of every other output) that
 * atomic_file_commit fsyncs and renames onto path; on failure it is removed.
 * write(std::ostream &) produces the bytes. */
template <class W> void vdb_write_atomic(pbdr_context *ctx, const char *path, W &&write)
{
    atomic_file af;
    vdb_check(atomic_file_open(ctx, path, &af));
    try {
        std::ofstream os(af.temp_path, std::ios_base::out | std::ios_base::binary | std::ios_base::trunc);
        if (os)
            write(os);
        if (os)
            os.flush();
        if (os)
            os.close();
        if (!os)
            throw vdb_failure(PBDR_ERROR_IO, std::string("cannot write temporary file ") + af.temp_path);
        /* af.fp is the same inode (created O_EXCL, then written through the
         * stream above, nothing buffered in af.fp): commit's fsync and rename
         * publish the complete file. */
    } catch (...) {
        atomic_file_abort(&af);
        throw;
    }
    vdb_check(atomic_file_commit(ctx, &af));
}

void vdb_write_grids(pbdr_context *ctx, const char *path, const openvdb::GridCPtrVec &grids)
{
    vdb_checked_writer writer(path);
    vdb_write_atomic(ctx, path, [&](std::ostream &os) { writer.write_to(os, grids); });
}

} // namespace

/* ------------------------------------------------------------ C interface */

extern "C" pbdr_status grid_load_vdb(pbdr_context *ctx, const char *path, const char *grid_name, grid *g)
{
    if (!path || !g)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "grid_load_vdb: path and grid are required");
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

extern "C" pbdr_status grid_save_vdb(pbdr_context *ctx, const char *path, const char *grid_name, const grid *g)
{
    if (!path || !g)
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "grid_save_vdb: path and grid are required");
    if (g->channels != 1 && g->channels != 3)
        return pbdr_fail(ctx, PBDR_ERROR_UNSUPPORTED, "%s: a grid of %d channels cannot be written as VDB (1 or 3)",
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
        vdb_write_grids(ctx, path, openvdb::GridCPtrVec{vg});
    });
}

/* out receives one value per point for a float grid, three (interleaved) for
 * a vec3s grid. */
extern "C" pbdr_status grid_vdb_reference_sample(pbdr_context *ctx, const char *path, const char *grid_name,
                                                 const float *points_xyz, size_t n, float *out)
{
    if (!path || (n && (!points_xyz || !out)))
        return pbdr_fail(ctx, PBDR_ERROR_INVALID_ARGUMENT, "grid_vdb_reference_sample: missing argument");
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

/* Test support (declared in tests/test_vdb.c, not in a header): writes a .vdb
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
extern "C" pbdr_status grid_vdb_write_test_file(pbdr_context *ctx, const char *path, const char *kind)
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
