/* Structural validation of .vdb files before OpenVDB reads them (see
 * media/vdb_scan.hpp for why).
 *
 * The walk mirrors OpenVDB 10's readers for file format versions 222 to 224:
 *   file     magic, version, library version, offsets flag, uuid, metadata,
 *            grid count, then per grid a descriptor (names, type, instance
 *            parent, three stream offsets) and the grid itself;
 *   grid     compression flags (uint32), metadata, transform (map type name
 *            and the map's fields), then unless the grid is an instance its
 *            tree: topology, then buffers (Archive::readGrid);
 *   topology buffer count, root background, tile and child counts, root
 *            tiles (origin, value, active byte), root children, each an
 *            internal node: child mask, value mask, its tile values as one
 *            value block, then its children in mask order, down to the leaves'
 *            value masks (RootNode/InternalNode/LeafNode::readTopology);
 *   buffers  per leaf in tree order: value mask, one value block
 *            (LeafNode::readBuffers);
 *   values   a flag byte, optional inactive values and selection mask, then
 *            the stored values (all, or only the active ones under active-mask
 *            compression, as 16-bit floats for half grids) as a block: raw,
 *            or int64 size then zlib or blosc bytes, a size <= 0 meaning
 *            -size raw bytes (io::readCompressedValues, readData).
 * Block sizes must equal what the node holds (OpenVDB copies first, checks
 * after); blosc blocks must pass blosc_cbuffer_validate with their header's
 * compressed size equal to the stored size (blosc trusts its header). The tile
 * values of internal nodes are decompressed here as well: OpenVDB reads them
 * while it builds the topology, where a failing block would leak the node
 * being built. Root entries must be aligned, unique and sorted, as every
 * writer stores them: RootNode keeps its children in a sorted map, so a
 * duplicate would leak a node and an unsorted file would pair leaf buffers
 * with the wrong leaves. */
#include <stdint.h>
#include <string.h>

#include <algorithm>
#include <string>
#include <utility>
#include <vector>

#include <blosc.h>
#include <zlib.h>

#include <openvdb/openvdb.h>
#include <openvdb/io/Compression.h>
#include <openvdb/io/GridDescriptor.h>
#include <openvdb/math/Maps.h>

#include "media/vdb_scan.hpp"

namespace {

vdb_failure corrupt(const std::string &what)
{
    return vdb_failure(PBDR_ERROR_PARSE, "corrupt file (" + what + ")");
}

/* Reads from is with every length checked against the file's size. */
class bounded_reader {
public:
    bounded_reader(std::istream &is, uint64_t size) : is_(is), size_(size) {}
    uint64_t pos() { return (uint64_t)is_.tellg(); }
    void need(uint64_t n, const char *what)
    {
        const uint64_t p = pos();
        if (p > size_ || n > size_ - p)
            throw vdb_failure(PBDR_ERROR_PARSE, std::string("truncated or corrupt file (") + what + " at byte " +
                                                    std::to_string(p) + ")");
    }
    void read(void *dst, uint64_t n, const char *what)
    {
        need(n, what);
        if (n)
            is_.read(static_cast<char *>(dst), (std::streamsize)n);
    }
    template <class T> T pod(const char *what)
    {
        T v;
        read(&v, sizeof v, what);
        return v;
    }
    std::string str(const char *what, uint32_t max_len)
    {
        const uint32_t n = pod<uint32_t>(what);
        if (n > max_len)
            throw corrupt(std::string(what) + " of " + std::to_string(n) + " bytes");
        std::string s(n, '\0');
        read(&s[0], n, what);
        return s;
    }
    void skip(uint64_t n, const char *what)
    {
        need(n, what);
        is_.seekg((std::streamoff)n, std::ios_base::cur);
    }
    void seek(uint64_t p) { is_.seekg((std::streamoff)p, std::ios_base::beg); }

private:
    std::istream &is_;
    uint64_t size_;
};

const uint32_t max_name = 1u << 16;

/* MetaMap::readMeta: count, then (name, type name, byte count, bytes). A
 * registered fixed-size type reads sizeof(T) whatever the count says, so the
 * count must match for OpenVDB to stay where this walk is; strings read their
 * count, unregistered types (DelayedLoadMetadata is unregistered by vdb_io.cpp)
 * are kept as opaque bytes. Bool values are read into a C++ bool, so must be 0
 * or 1. Returns the value of the last "is_saved_as_half_float" entry (0 when
 * there is none): readMeta replaces the grid's metadata, so this entry, not
 * the descriptor's "_HalfFloat" suffix, decides how OpenVDB reads the values. */
bool scan_meta_map(bounded_reader &r)
{
    bool half = false;
    const std::string bool_type = openvdb::BoolMetadata::staticTypeName();
    const uint32_t count = r.pod<uint32_t>("metadata count");
    for (uint32_t i = 0; i < count; i++) { /* each entry consumes >= 12 bytes: bounded by the file */
        const std::string name = r.str("metadata name", max_name);
        const std::string type = r.str("metadata type", max_name);
        const uint32_t n = r.pod<uint32_t>("metadata size");
        const bool half_entry = name == openvdb::GridBase::META_SAVE_HALF_FLOAT;
        if (half_entry && type != bool_type)
            throw corrupt("metadata '" + name + "' of type " + type + ", not bool");
        if (type != openvdb::StringMetadata::staticTypeName() && openvdb::Metadata::isRegisteredType(type)) {
            const uint32_t want = openvdb::Metadata::createMetadata(type)->size();
            if (n != want)
                throw corrupt("metadata '" + name + "' of type " + type + " holds " + std::to_string(n) +
                              " bytes, not " + std::to_string(want));
        }
        if (type == bool_type) {
            const uint8_t b = r.pod<uint8_t>("metadata value");
            if (b > 1)
                throw corrupt("metadata '" + name + "' is a bool holding " + std::to_string(b));
            if (half_entry)
                half = b;
        } else {
            r.skip(n, "metadata value");
        }
    }
    return half;
}

/* Transform::read: the map's type name, then its fields. The linear maps are
 * fixed size; a frustum map is refused here (pbdr needs an affine index-to-
 * world map, and the frustum reader recurses into a second map by name). */
void scan_transform(bounded_reader &r, const vdb_descriptor &d)
{
    namespace m = openvdb::math;
    const uint64_t mat = sizeof(openvdb::Mat4d), vec = sizeof(openvdb::Vec3d);
    const std::pair<std::string, uint64_t> linear[] = {
        {m::AffineMap::mapType(), mat},
        {m::UnitaryMap::mapType(), mat},
        {m::ScaleMap::mapType(), 5 * vec}, /* scale, voxel size, inverse, inverse squared, half inverse */
        {m::UniformScaleMap::mapType(), 5 * vec},
        {m::TranslationMap::mapType(), vec},
        {m::ScaleTranslateMap::mapType(), 6 * vec}, /* translation, then a ScaleMap's five */
        {m::UniformScaleTranslateMap::mapType(), 6 * vec},
    };
    const std::string type = r.str("transform type", 256);
    for (const auto &l : linear)
        if (type == l.first) {
            r.skip(l.second, "transform");
            return;
        }
    if (type == m::NonlinearFrustumMap::mapType())
        throw vdb_failure(PBDR_ERROR_UNSUPPORTED, "grid '" + d.name + "' has a non-affine (" + type + ") transform");
    throw corrupt("grid '" + d.name + "' has an unknown transform type '" + type + "'");
}

/* Bytes per value in a tree's nodes and in its value blocks. */
struct value_layout {
    std::string grid_type;
    uint32_t bytes;      /* sizeof(ValueType): background, root tiles, inactive values */
    uint32_t half_bytes; /* stored size of a value in a half grid's blocks */
    bool real;           /* half grids store real types as halves; others unchanged */
};

template <class GridT> value_layout layout_of()
{
    using V = typename GridT::ValueType;
    using H = openvdb::io::RealToHalf<V>;
    return {GridT::gridType(), (uint32_t)sizeof(V), (uint32_t)sizeof(typename H::HalfT), (bool)H::isReal};
}

/* The trees this walk knows: the standard 5-4-3 configuration of the value
 * types OpenVDB stores with LeafNode<T, 3>'s generic layout (bool and mask
 * leaves store bits, point leaves attribute arrays: not walked). */
bool find_layout(const std::string &grid_type, value_layout *out)
{
    const value_layout known[] = {
        layout_of<openvdb::FloatGrid>(), layout_of<openvdb::DoubleGrid>(), layout_of<openvdb::Int32Grid>(),
        layout_of<openvdb::Int64Grid>(), layout_of<openvdb::Vec3SGrid>(), layout_of<openvdb::Vec3DGrid>(),
        layout_of<openvdb::Vec3IGrid>(),
    };
    for (const value_layout &l : known)
        if (l.grid_type == grid_type) {
            *out = l;
            return true;
        }
    return false;
}

typedef std::vector<uint64_t> node_mask;

uint32_t mask_count(const node_mask &m)
{
    uint32_t n = 0;
    for (uint64_t w : m)
        n += (uint32_t)__builtin_popcountll(w);
    return n;
}

class tree_walk {
public:
    tree_walk(bounded_reader &r, const vdb_descriptor &d, const value_layout &lay, uint32_t compression, bool half,
              bool seekable)
        : r_(r), d_(d), lay_(lay), compression_(compression), half_(half && lay.real), seekable_(seekable)
    {
    }

    void topology()
    {
        const int32_t buffers = r_.pod<int32_t>("buffer count");
        if (buffers != 1)
            throw corrupt("grid '" + d_.name + "' has a tree with " + std::to_string(buffers) + " buffers");
        r_.skip(lay_.bytes, "background value");
        const uint32_t tiles = r_.pod<uint32_t>("root tile count");
        const uint32_t children = r_.pod<uint32_t>("root child count");
        std::vector<root_key> tile_keys;
        for (uint32_t i = 0; i < tiles; i++) { /* each tile consumes >= 17 bytes: bounded by the file */
            const root_key k = key("root tile");
            if (!tile_keys.empty() && !(tile_keys.back() < k))
                throw corrupt("grid '" + d_.name + "': root tiles out of order");
            tile_keys.push_back(k);
            r_.skip(lay_.bytes, "root tile value");
            if (r_.pod<uint8_t>("root tile state") > 1) /* read into a bool */
                throw corrupt("grid '" + d_.name + "': a root tile's active flag is neither 0 nor 1");
        }
        root_key last;
        for (uint32_t i = 0; i < children; i++) {
            const root_key k = key("root child");
            if ((i > 0 && !(last < k)) || std::binary_search(tile_keys.begin(), tile_keys.end(), k))
                throw corrupt("grid '" + d_.name + "': root children out of order or repeated");
            last = k;
            internal(5);
        }
    }

    void buffers()
    {
        for (uint32_t active : leaf_active_) {
            if (seekable_) {
                r_.skip(leaf_mask_bytes, "leaf value mask");
            } else {
                active = mask_count(mask(512, "leaf value mask"));
            }
            values(512, active, /*decode=*/false);
        }
    }

private:
    static const uint64_t leaf_mask_bytes = 512 / 8;
    typedef std::pair<std::pair<int32_t, int32_t>, int32_t> root_key; /* Coord's order: x, then y, then z */

    root_key key(const char *what)
    {
        int32_t c[3];
        r_.read(c, sizeof c, what);
        const int32_t dim = 1 << (5 + 4 + 3); /* a root child's extent */
        for (int a = 0; a < 3; a++)
            if (c[a] % dim != 0)
                throw corrupt("grid '" + d_.name + "': " + what + " at (" + std::to_string(c[0]) + ", " +
                              std::to_string(c[1]) + ", " + std::to_string(c[2]) + ") off the " +
                              std::to_string(dim) + "-voxel lattice");
        return {{c[0], c[1]}, c[2]};
    }

    node_mask mask(uint32_t bits, const char *what)
    {
        node_mask m(bits / 64);
        r_.read(m.data(), bits / 8, what);
        return m;
    }

    /* InternalNode<., log2dim>::readTopology, recursively. */
    void internal(int log2dim)
    {
        const uint32_t n = 1u << (3 * log2dim);
        const node_mask child = mask(n, "child mask"), value = mask(n, "value mask");
        values(n, mask_count(value), /*decode=*/true);
        for (uint32_t i = 0; i < n; i++)
            if (child[i / 64] >> (i % 64) & 1) {
                if (log2dim == 5)
                    internal(4);
                else
                    leaf_active_.push_back(mask_count(mask(512, "leaf value mask")));
            }
    }

    /* io::readCompressedValues for a node of `all` values, `active` of them on. */
    void values(uint32_t all, uint32_t active, bool decode)
    {
        namespace io = openvdb::io;
        const int8_t flag = r_.pod<int8_t>("node value flags");
        if (flag == io::NO_MASK_AND_ONE_INACTIVE_VAL || flag == io::MASK_AND_ONE_INACTIVE_VAL ||
            flag == io::MASK_AND_TWO_INACTIVE_VALS)
            r_.skip(flag == io::MASK_AND_TWO_INACTIVE_VALS ? 2 * lay_.bytes : lay_.bytes, "inactive values");
        if (flag == io::MASK_AND_NO_INACTIVE_VALS || flag == io::MASK_AND_ONE_INACTIVE_VAL ||
            flag == io::MASK_AND_TWO_INACTIVE_VALS)
            r_.skip(all / 8, "selection mask");
        const bool only_active = (compression_ & io::COMPRESS_ACTIVE_MASK) && flag != io::NO_MASK_AND_ALL_VALS;
        const uint32_t count = only_active ? active : all;
        if (half_ && count == 0) /* HalfReader reads nothing at all */
            return;
        block((uint64_t)count * (half_ ? lay_.half_bytes : lay_.bytes), decode);
    }

    /* readData: `bytes` bytes, raw or as a zlib or blosc block. */
    void block(uint64_t bytes, bool decode)
    {
        namespace io = openvdb::io;
        const bool blosc = compression_ & io::COMPRESS_BLOSC, zip = !blosc && (compression_ & io::COMPRESS_ZIP);
        if (!blosc && !zip) {
            r_.skip(bytes, "value block");
            return;
        }
        const int64_t n = r_.pod<int64_t>("value block size");
        if (n <= 0) { /* stored raw */
            if (n == INT64_MIN || (uint64_t)-n != bytes)
                throw corrupt("grid '" + d_.name + "': a value block holds " + std::to_string(0 - (uint64_t)n) +
                              " bytes where its node has " + std::to_string(bytes));
            r_.skip(bytes, "value block");
            return;
        }
        r_.need((uint64_t)n, "value block");
        if (zip && !decode) {
            r_.skip((uint64_t)n, "value block");
            return;
        }
        src_.resize((size_t)n);
        r_.read(src_.data(), (uint64_t)n, "value block");
        if (blosc) {
            size_t nbytes = 0, cbytes = 0, blocksize = 0;
            if (n < BLOSC_MIN_HEADER_LENGTH)
                throw corrupt("grid '" + d_.name + "': a blosc block shorter than its header");
            blosc_cbuffer_sizes(src_.data(), &nbytes, &cbytes, &blocksize);
            if (cbytes != (size_t)n || blosc_cbuffer_validate(src_.data(), (size_t)n, &nbytes) != 0 ||
                nbytes != bytes)
                throw corrupt("grid '" + d_.name + "': a blosc block of " + std::to_string(n) + " bytes whose header says " +
                              std::to_string(cbytes) + " bytes holding " + std::to_string(nbytes) + ", where its node has " +
                              std::to_string(bytes));
        }
        if (!decode)
            return;
        dst_.resize((size_t)bytes);
        bool ok;
        if (blosc) {
            ok = blosc_decompress_ctx(src_.data(), dst_.data(), (size_t)bytes, 1) == (int)bytes;
        } else {
            uLongf out = (uLongf)bytes;
            ok = uncompress(dst_.data(), &out, src_.data(), (uLong)n) == Z_OK && out == bytes;
        }
        if (!ok)
            throw corrupt("grid '" + d_.name + "': a " + (blosc ? "blosc" : "zlib") + " block does not decompress");
    }

    bounded_reader &r_;
    const vdb_descriptor &d_;
    const value_layout lay_;
    const uint32_t compression_;
    const bool half_, seekable_;
    std::vector<uint32_t> leaf_active_; /* active voxels per leaf, in buffer order */
    std::vector<unsigned char> src_, dst_;
};

/* The grid that starts at the stream's position (after its descriptor). */
void scan_grid(bounded_reader &r, const vdb_descriptor &d, bool seekable)
{
    const uint32_t compression = r.pod<uint32_t>("grid compression");
    const bool half = scan_meta_map(r);
    scan_transform(r, d);
    if (!d.parent.empty()) /* an instance: its tree is its parent's */
        return;
    value_layout lay;
    if (!find_layout(d.type, &lay))
        throw vdb_failure(PBDR_ERROR_UNSUPPORTED, "grid '" + d.name + "' has a tree of type " + d.type +
                                                      ", which pbdr does not read");
    tree_walk w(r, d, lay, compression, half, seekable);
    w.topology();
    if (seekable && r.pos() != (uint64_t)d.block_pos)
        throw corrupt("grid '" + d.name + "': its topology ends at byte " + std::to_string(r.pos()) +
                      ", its descriptor says " + std::to_string(d.block_pos));
    w.buffers();
}

/* GridDescriptor::read. */
vdb_descriptor scan_descriptor(bounded_reader &r)
{
    vdb_descriptor d;
    d.start = (std::streamoff)r.pos();
    d.unique_name = r.str("grid name", max_name);
    d.name = openvdb::io::GridDescriptor::stripSuffix(d.unique_name);
    d.type = r.str("grid type", max_name);
    const std::string half = "_HalfFloat";
    if (d.type.size() > half.size() && d.type.compare(d.type.size() - half.size(), half.size(), half) == 0) {
        d.type.resize(d.type.size() - half.size());
        d.half = true;
    }
    d.parent = r.str("instance parent", max_name);
    d.grid_pos = r.pod<int64_t>("grid offset");
    d.block_pos = r.pod<int64_t>("grid offset");
    d.end_pos = r.pod<int64_t>("grid offset");
    return d;
}

} // namespace

vdb_scan vdb_scan_file(std::istream &is, uint64_t size)
{
    bounded_reader r(is, size);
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
    (void)scan_meta_map(r); /* file metadata: OpenVDB never reads it here */
    const int32_t count = r.pod<int32_t>("grid count");
    if (count < 0)
        throw corrupt("negative grid count");
    scan.grids_start = (std::streamoff)r.pos();
    for (int32_t i = 0; i < count; i++) { /* each grid consumes >= 36 bytes: bounded by the file */
        vdb_descriptor d = scan_descriptor(r);
        if (scan.seekable) {
            /* An instance has no tree: OpenVDB leaves its block offset at 0. */
            const bool blocks_ok = d.parent.empty() ? d.block_pos >= d.grid_pos && d.end_pos >= d.block_pos
                                                    : d.end_pos >= d.grid_pos;
            if (d.grid_pos != (int64_t)r.pos() || !blocks_ok || (uint64_t)d.end_pos > size)
                throw vdb_failure(PBDR_ERROR_PARSE, "truncated or corrupt file (grid '" + d.name + "' spans bytes " +
                                                        std::to_string(d.grid_pos) + " to " +
                                                        std::to_string(d.end_pos) + " of " + std::to_string(size) +
                                                        ")");
            r.seek((uint64_t)d.end_pos);
        } else {
            scan_grid(r, d, false);
        }
        scan.grids.push_back(d);
    }
    return scan;
}

void vdb_check_grid(std::istream &is, uint64_t size, const vdb_scan &scan, const vdb_descriptor &d)
{
    bounded_reader r(is, size);
    r.seek((uint64_t)d.grid_pos);
    scan_grid(r, d, scan.seekable);
    if (r.pos() != (uint64_t)d.end_pos)
        throw corrupt("grid '" + d.name + "' ends at byte " + std::to_string(r.pos()) + ", its descriptor says " +
                      std::to_string(d.end_pos));
}
