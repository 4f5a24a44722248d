#!/usr/bin/env bash
# Render a run's report.html in headless Chromium at a narrow window, save screenshots to look
# at, and fail if the page is wider than the window (a table or figure overflowing it).
#
#   tests/report-at-800px.sh RUN_DIR [WIDTH]
#
# Needs Debian's chromium (`apt-get install chromium`). Writes RUN_DIR/screenshot-<WIDTH>px.png.
set -euo pipefail
dir=${1:?usage: tests/report-at-800px.sh RUN_DIR [WIDTH]}
width=${2:-800}
page="$dir/report.html"
[[ -f $page ]] || { echo "error: $page: no such file (run \`shoal report $dir\` first)" >&2; exit 2; }
chromium=$(command -v chromium || command -v chromium-browser || true)
[[ -n $chromium ]] || { echo "error: chromium not found (apt-get install chromium)" >&2; exit 2; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# A copy beside the original (its figures are relative links) that records its own width.
probe="$dir/.width-probe.html"
trap 'rm -rf "$work" "$probe"' EXIT
sed 's#</body>#<script>document.body.dataset.scrollWidth = document.documentElement.scrollWidth;</script></body>#' \
  "$page" > "$probe"
flags=(--headless --no-sandbox --disable-gpu --disable-quic --no-first-run
  --disable-background-networking --disable-component-update --disable-sync
  --user-data-dir="$work/profile" --hide-scrollbars --window-size="$width,4000")
measured=$("$chromium" "${flags[@]}" --dump-dom "file://$(realpath "$probe")" 2>/dev/null |
  grep -o 'data-scroll-width="[0-9]*"' | grep -o '[0-9]*' || true)
[[ -n $measured ]] || { echo "error: chromium did not render $page" >&2; exit 1; }
"$chromium" "${flags[@]}" --screenshot="$(realpath "$dir")/screenshot-${width}px.png" \
  "file://$(realpath "$page")" >/dev/null 2>&1
echo "page width at a ${width} px window: ${measured} px; screenshot in $dir/screenshot-${width}px.png"
if (( measured > width )); then
  echo "error: $page is ${measured} px wide, wider than the ${width} px window" >&2
  exit 1
fi
