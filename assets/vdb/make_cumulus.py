"""Writes assets/vdb/cumulus.vdb with OpenVDB's own Python bindings, from a cloud field that
cloudscape exported (so the file is a real OpenVDB file, Blosc-compressed, 16-bit floats):

    cloudscape export-volume -o /tmp/vx --res 128 --set clouds.extent=3000 \
        --set clouds.noise_scale=4000 --set clouds.coverage=0.6 --set clouds.seed=3
    apt-get install python3-openvdb
    /usr/bin/python3 assets/vdb/make_cumulus.py /tmp/vx/density.vol assets/vdb/cumulus.vdb

The density is σt / 0.02 1/m (so `clouds.grid_density_scale = 0.02` gives back the field) times a
window that fades it out toward the box's sides, so the file holds whole clouds and not a slab
cut out of a field; the grid is Z-up like a Blender export, and one unit is one metre.
"""
import struct
import sys

import numpy as np
import pyopenvdb as vdb

src, dst = sys.argv[1], sys.argv[2]
raw = open(src, "rb").read()
nx, ny, nz = struct.unpack_from("<3i", raw, 8)
lo = struct.unpack_from("<3f", raw, 24)
hi = struct.unpack_from("<3f", raw, 36)
sigma = np.frombuffer(raw, dtype="<f4", offset=48).reshape(nz, ny, nx)  # [z][y][x]
x = (np.arange(nx) + 0.5) / nx * 2 - 1
z = (np.arange(nz) + 0.5) / nz * 2 - 1
r = np.sqrt(x[None, None, :] ** 2 + z[:, None, None] ** 2)
window = np.clip((0.95 - r) / 0.35, 0, 1) ** 2
density = (sigma / 0.02 * window).astype(np.float32)
# Our y-up (x, y, z) is Blender's (x, -z, y): index [i, j, k] of a Z-up grid.
zup = np.ascontiguousarray(np.transpose(density, (2, 0, 1))[:, ::-1, :])  # [x][-z][y]
grid = vdb.FloatGrid()
grid.copyFromArray(zup, tolerance=1e-3)
grid.name = "density"
grid.gridClass = vdb.GridClass.FOG_VOLUME
grid.saveFloatAsHalf = True
cell = [(hi[a] - lo[a]) / n for a, n in enumerate((nx, ny, nz))]
# Cells of cell[0] × cell[2] (horizontal) × cell[1] (up) metres.
grid.transform = vdb.createLinearTransform(
    [[cell[0], 0, 0, 0], [0, cell[2], 0, 0], [0, 0, cell[1], 0], [0, 0, 0, 1]]
)
vdb.write(dst, grids=[grid])
print(f"{dst}: {zup.shape} voxels, {grid.activeVoxelCount()} active, max {density.max():.3f}")
