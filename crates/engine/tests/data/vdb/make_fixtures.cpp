// Writes the OpenVDB test files of `crates/engine/tests/data/vdb/` with the OpenVDB library
// itself, and beside each density grid the values OpenVDB reads back from the file, so the
// engine's reader is checked against the reference implementation.
//
//   apt-get install libopenvdb-dev g++
//   g++ -std=c++17 -O1 make_fixtures.cpp -o make_fixtures -lopenvdb -ltbb -lImath-3_1 && ./make_fixtures
//
// Expected-value files (`*.expected`): int32 min[3], int32 max[3] (the active voxel bounding
// box, inclusive), then float32 values over it, x fastest, then y, then z.
#include <openvdb/openvdb.h>
#include <openvdb/tools/LevelSetSphere.h>
#include <cmath>
#include <fstream>

using namespace openvdb;

// A lumpy puff over negative and positive indices, crossing leaf and internal-node bounds,
// plus an 8³-aligned constant block that OpenVDB stores as tiles.
static FloatGrid::Ptr puff() {
    auto grid = FloatGrid::create(0.0f);
    grid->setName("density");
    grid->setGridClass(GRID_FOG_VOLUME);
    auto acc = grid->getAccessor();
    for (int k = -16; k < 16; ++k)
        for (int j = -6; j < 18; ++j)
            for (int i = -20; i < 20; ++i) {
                double x = i / 20.0, y = (j - 6) / 12.0, z = k / 16.0;
                double r = std::sqrt(x * x + y * y + z * z);
                double d = (1.0 - r) * (0.7 + 0.3 * std::sin(0.9 * i + 0.5 * j - 0.7 * k));
                if (d > 0.0) acc.setValue(Coord(i, j, k), float(d));
            }
    grid->fill(CoordBBox(Coord(24, 0, -8), Coord(39, 15, 7)), 0.25f, true);
    return grid;
}

static void dump(const std::string& vdb, const std::string& name, const std::string& out) {
    io::File file(vdb);
    file.open();
    auto base = file.readGrid(name);
    file.close();
    auto grid = gridPtrCast<FloatGrid>(base);
    CoordBBox b = grid->evalActiveVoxelBoundingBox();
    std::ofstream os(out, std::ios::binary);
    for (int a = 0; a < 3; ++a) { int32_t v = b.min()[a]; os.write((char*)&v, 4); }
    for (int a = 0; a < 3; ++a) { int32_t v = b.max()[a]; os.write((char*)&v, 4); }
    auto acc = grid->getConstAccessor();
    for (int k = b.min().z(); k <= b.max().z(); ++k)
        for (int j = b.min().y(); j <= b.max().y(); ++j)
            for (int i = b.min().x(); i <= b.max().x(); ++i) {
                float v = acc.getValue(Coord(i, j, k));
                os.write((char*)&v, 4);
            }
}

static void write(const std::string& path, GridPtrVec grids, uint32_t compression) {
    io::File file(path);
    file.setCompression(compression);
    file.write(grids);
    file.close();
}

int main() {
    initialize();
    const uint32_t blosc = io::COMPRESS_BLOSC | io::COMPRESS_ACTIVE_MASK;
    const uint32_t zip = io::COMPRESS_ZIP | io::COMPRESS_ACTIVE_MASK;

    // The same grid with each compression; voxel size 1, no translation.
    write("puff_blosc.vdb", {puff()}, blosc);
    write("puff_zip.vdb", {puff()}, zip);
    write("puff_none.vdb", {puff()}, io::COMPRESS_NONE);
    dump("puff_blosc.vdb", "density", "puff.expected");

    // Saved as 16-bit floats.
    auto half = puff();
    half->setSaveFloatAsHalf(true);
    write("puff_half.vdb", {half}, blosc);
    dump("puff_half.vdb", "density", "puff_half.expected");

    // A double grid with the same values.
    {
        auto f = puff();
        auto d = DoubleGrid::create(0.0);
        d->setName("density");
        auto acc = d->getAccessor();
        for (auto it = f->cbeginValueOn(); it; ++it) {
            CoordBBox b;
            it.getBoundingBox(b);
            if (it.isVoxelValue()) acc.setValue(it.getCoord(), double(*it));
            else d->fill(b, double(*it), true);
        }
        write("puff_double.vdb", {d}, zip);
    }

    // Two grids, the density second, with non-uniform voxels and a translation.
    {
        auto temp = FloatGrid::create(0.0f);
        temp->setName("temperature");
        temp->getAccessor().setValue(Coord(0, 0, 0), 300.0f);
        auto d = puff();
        d->setTransform(math::Transform::Ptr(new math::Transform(math::MapBase::Ptr(
            new math::ScaleTranslateMap(Vec3d(0.5, 0.25, 2.0), Vec3d(10.0, 20.0, -30.0))))));
        write("scaled_two_grids.vdb", {temp, d}, blosc);
    }

    // Files the reader refuses with a clear message.
    {
        auto ls = tools::createLevelSetSphere<FloatGrid>(4.0f, Vec3f(0, 0, 0), 1.0f);
        ls->setName("surface");
        write("level_set.vdb", {ls}, blosc);

        auto r = FloatGrid::create(0.0f);
        r->setName("density");
        r->getAccessor().setValue(Coord(1, 2, 3), 0.5f);
        math::Mat4d m = math::Mat4d::identity();
        m.setToRotation(math::Vec3d(0, 1, 0), 0.5);
        r->setTransform(math::Transform::createLinearTransform(m));
        write("rotated.vdb", {r}, blosc);

        auto v = Vec3SGrid::create();
        v->setName("velocity");
        v->getAccessor().setValue(Coord(0, 0, 0), Vec3s(1, 0, 0));
        write("vector_only.vdb", {v}, blosc);

        // Two voxels two billion voxels apart (moved to `tests/fuzz_corpus/`).
        auto far = FloatGrid::create(0.0f);
        far->setName("density");
        far->getAccessor().setValue(Coord(-1000000000, 0, 0), 1.0f);
        far->getAccessor().setValue(Coord(1000000000, 5, 5), 1.0f);
        write("vdb_far_apart.vdb", {far}, blosc);
    }
    return 0;
}
