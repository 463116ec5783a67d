#!/usr/bin/env bash
# Real-window smoke check of the viewer: start it under Xvfb (Mesa llvmpipe gives glow an
# OpenGL context), pause the wind, take a screenshot, orbit with a left-drag, take another, and
# assert that the window shows the side panel and a rendered picture, and that the picture
# changed after the drag. It waits for the first picture and for each picture to hold still
# (the refinements done) rather than pausing for fixed times, which a busy machine outlasts.
# Needs: xvfb, xdotool, imagemagick (import, compare, convert).
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${1:-${CARGO_TARGET_DIR:-target}/release/cloudscape}
[ -x "$bin" ] || cargo build --release --quiet

work=$(mktemp -d)
display=":$((90 + RANDOM % 100))"
cleanup() {
  [ -n "${viewer:-}" ] && kill "$viewer" 2>/dev/null || true
  [ -n "${xvfb:-}" ] && kill "$xvfb" 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT

Xvfb "$display" -screen 0 1400x900x24 -nolisten tcp >/dev/null 2>&1 &
xvfb=$!
export DISPLAY=$display
unset WAYLAND_DISPLAY
# A fresh home: no persisted state, so the viewer opens the bundled default scene.
export HOME="$work/home" XDG_DATA_HOME="$work/home/.local/share" XDG_CONFIG_HOME="$work/home/.config"
mkdir -p "$HOME"
sleep 1

"$bin" >"$work/viewer.log" 2>&1 &
viewer=$!
for _ in $(seq 1 60); do
  win=$(xdotool search --name 'cloudscape$' 2>/dev/null | head -1 || true)
  [ -n "$win" ] && break
  sleep 0.5
done
[ -n "${win:-}" ] || { echo "viewer-smoke: no window appeared"; cat "$work/viewer.log"; exit 1; }

shot() { import -window root "$1"; }
# std-dev of a region (0..1) and its mean grey level (0..1).
stat() { convert "$1" -crop "$2" +repage -colorspace Gray -format "%[fx:standard_deviation] %[fx:mean]" info:; }
canvas_region="500x560+700+140"
panel_region="260x600+0+40"

# The canvas's RMSE between two screenshots (0 = the same picture).
canvas_change() {
  convert "$1" -crop "$canvas_region" +repage "$work/ca.png"
  convert "$2" -crop "$canvas_region" +repage "$work/cb.png"
  compare -metric RMSE "$work/ca.png" "$work/cb.png" null: 2>&1 | sed -E 's/.*\(([0-9.e-]+)\).*/\1/' || true
}
# Waits (up to 40 s) until the canvas holds still for a second: the refinements are done. A
# slow or busy machine takes longer than a fixed pause would allow.
settle() {
  shot "$work/s0.png"
  for _ in $(seq 1 40); do
    sleep 1
    shot "$work/s1.png"
    awk -v c="$(canvas_change "$work/s0.png" "$work/s1.png")" 'BEGIN { exit !(c < 0.001) }' && break
    mv "$work/s1.png" "$work/s0.png"
  done
  if [ -f "$work/s1.png" ]; then mv "$work/s1.png" "$1"; else mv "$work/s0.png" "$1"; fi
}

# The cache builds and the first frames: wait (up to 60 s) for a picture on the canvas.
for _ in $(seq 1 60); do
  sleep 1
  shot "$work/first.png"
  sd=$(stat "$work/first.png" "$canvas_region")
  awk -v s="${sd% *}" 'BEGIN { exit !(s > 0.03) }' && break
done
xdotool mousemove 950 420
xdotool windowfocus "$win" 2>/dev/null || true   # no window manager: give it the keyboard
xdotool key space            # pause the wind so only the drag changes the picture
settle "$work/before.png"    # the full-quality refinement

xdotool mousemove 950 420; sleep 0.1
xdotool mousedown 1; sleep 0.15
for _ in $(seq 1 12); do xdotool mousemove_relative -- 20 5; sleep 0.05; done
sleep 0.1; xdotool mouseup 1
# Wait (up to 40 s) for the moved picture, then for its refinement.
for _ in $(seq 1 40); do
  sleep 1
  shot "$work/moved.png"
  awk -v c="$(canvas_change "$work/before.png" "$work/moved.png")" 'BEGIN { exit !(c > 0.02) }' && break
done
settle "$work/after.png"

panel=$(stat "$work/before.png" "$panel_region")
canvas=$(stat "$work/before.png" "$canvas_region")
panel_sd=${panel% *} panel_mean=${panel#* } canvas_sd=${canvas% *}
convert "$work/before.png" -crop "$canvas_region" +repage "$work/a.png"
convert "$work/after.png" -crop "$canvas_region" +repage "$work/b.png"
changed=$(compare -metric RMSE "$work/a.png" "$work/b.png" null: 2>&1 | sed -E 's/.*\(([0-9.e-]+)\).*/\1/' || true)
echo "viewer-smoke: panel std-dev $panel_sd mean $panel_mean; canvas std-dev $canvas_sd; change after drag (RMSE) $changed"
mkdir -p target/viewer-smoke && cp "$work/before.png" "$work/after.png" target/viewer-smoke/

# Paused: with no input the picture must stay the same (nothing re-rendered).
sleep 2
shot "$work/idle.png"
convert "$work/idle.png" -crop "$canvas_region" +repage "$work/c.png"
idle_change=$(compare -metric RMSE "$work/b.png" "$work/c.png" null: 2>&1 | sed -E 's/.*\(([0-9.e-]+)\).*/\1/' || true)
echo "viewer-smoke: change while paused and idle (RMSE) $idle_change"

ok=1
awk -v c="$idle_change" 'BEGIN { exit !(c < 0.005) }' || { echo "viewer-smoke: the picture changed while paused (Space did not pause?)"; ok=0; }
awk -v s="$panel_sd" -v m="$panel_mean" 'BEGIN { exit !(s > 0.03 && m < 0.35) }' || { echo "viewer-smoke: the side panel is not visible"; ok=0; }
awk -v s="$canvas_sd" 'BEGIN { exit !(s > 0.03) }' || { echo "viewer-smoke: the canvas shows no picture"; ok=0; }
awk -v c="$changed" 'BEGIN { exit !(c > 0.02) }' || { echo "viewer-smoke: the picture did not change after the drag"; ok=0; }
kill -0 "$viewer" 2>/dev/null || { echo "viewer-smoke: the viewer exited"; cat "$work/viewer.log"; ok=0; }
[ "$ok" = 1 ] && echo "viewer-smoke: 1 passed, 0 failed" || { echo "viewer-smoke: 0 passed, 1 failed"; exit 1; }
