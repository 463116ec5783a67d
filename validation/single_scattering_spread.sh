#!/bin/bash
# The default integrator's single scattering against `reference` on a spread of scenes nobody
# tuned for: sun behind, in front, overhead and grazing; g from 0 to 0.9; thin to dense media;
# the presets; density grids at 64³ and 128³. Physical mode (black sky, no terrain, no ambient,
# no multiple-scattering approximation), 384 × 216, error over cloud pixels.
#
# Usage: validation/single_scattering_spread.sh [BIN] [WORKDIR]   (prints a Markdown table)
set -euo pipefail
B=${1:-target/release/cloudscape}
D=${2:-target/spread}
B=$(realpath "$B")
ROOT=$(cd "$(dirname "$0")/.." && pwd)
mkdir -p "$D"
cd "$D"
PHYS=(--set sky.model=black --set clouds.ambient=0 --set terrain.enabled=false
      --set clouds.powder=false --set clouds.multiscatter=false)
W=(--width 384 --height 216)
"$B" export-volume --out g64 --res 64 >/dev/null 2>&1
"$B" export-volume --out g128 --res 128 >/dev/null 2>&1
json() { python3 -c "import json,sys;d=json.load(open(sys.argv[1]));print($2)" "$1"; }
echo "| scene | cloud pixels | \`fast\` vs \`reference\` over cloud pixels | \`fast\` light + clouds ms |"
echo "|---|---|---|---|"
while IFS='|' read -r name args; do
  [ -z "$name" ] && continue
  # shellcheck disable=SC2086
  "$B" render $args "${PHYS[@]}" "${W[@]}" --set render.integrator=reference --out r.exr 2>/dev/null
  # shellcheck disable=SC2086
  "$B" render $args "${PHYS[@]}" "${W[@]}" --out f.exr --stats f.json 2>/dev/null
  "$B" compare f.exr r.exr --json > e.json
  echo "| $name | $(json e.json "d['cloud_pixels']") | $(json e.json "f\"{100*d['cloud_rel_rmse']:.2f} %\"") | $(json f.json "round(d['light_ms'] + d['clouds_ms'])") |"
done <<LIST
default (sun to the side)|
sun behind the camera|--set sun.azimuth_deg=30 --set sun.zenith_deg=40
sun in front, 30° up|--set sun.azimuth_deg=210 --set sun.zenith_deg=60
sun overhead|--set sun.zenith_deg=2
grazing sun 5° up, in front, g 0.9|--set sun.azimuth_deg=210 --set sun.zenith_deg=85 --set clouds.phase_g=0.9
grazing sun 5° up, behind|--set sun.azimuth_deg=30 --set sun.zenith_deg=85
g = 0|--set clouds.phase_g=0
g = 0.9, sun in front|--set clouds.phase_g=0.9 --set sun.azimuth_deg=210 --set sun.zenith_deg=70
thin, σ 0.005|--set clouds.density=0.005
dense, σ 0.2|--set clouds.density=0.2
low camera, sun in front|--set camera.pitch_deg=3 --set camera.distance=9000 --set sun.zenith_deg=75 --set sun.azimuth_deg=200
overcast preset|--scene $ROOT/assets/scenes/overcast.toml
sunset preset|--scene $ROOT/assets/scenes/sunset.toml
towering preset|--scene $ROOT/assets/scenes/towering.toml
grid 64³, sun behind|--set clouds.shape=grid --set clouds.grid="g64/density.vol" --set sun.azimuth_deg=30 --set sun.zenith_deg=40
grid 128³, low sun in front, g 0.8|--set clouds.shape=grid --set clouds.grid="g128/density.vol" --set sun.azimuth_deg=210 --set sun.zenith_deg=78 --set clouds.phase_g=0.8 --set camera.pitch_deg=12
LIST
