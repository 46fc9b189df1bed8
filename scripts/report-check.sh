#!/usr/bin/env bash
# The demo's report.html in headless Chromium at a phone's width: a screenshot, and a check
# that no image is broken and nothing overflows the 390-pixel width.
#
#   scripts/report-check.sh [OUT_DIR]      (default target/report-check)
#
# Installs Debian's chromium with apt-get if it is missing (as root, or through sudo).
# Builds ctmesh (release) unless CTMESH_BIN names a binary. The report itself holds no
# script: the measuring script runs in a wrapper page that shows the report in an iframe
# of that width, and its DOM is dumped.
# Writes OUT_DIR/demo/ (the demo), OUT_DIR/report-390.png (the screenshot) and
# OUT_DIR/check.txt (the measurements); exits non-zero if the check fails.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-target/report-check}
width=390
mkdir -p "$out"
out=$(cd "$out" && pwd)

if [ -n "${CTMESH_BIN:-}" ]; then
    bin=$CTMESH_BIN
else
    cargo build --release --quiet
    bin=$PWD/target/release/ctmesh
fi

browser=$(command -v chromium || command -v chromium-browser || true)
if [ -z "$browser" ]; then
    echo "report-check: installing chromium (apt-get)"
    sudo=""
    if [ "$(id -u)" != 0 ]; then sudo=sudo; fi
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq chromium >/dev/null
    browser=$(command -v chromium)
fi
echo "report-check: $("$browser" --version 2>/dev/null | head -1)"

rm -rf "$out/demo"
"$bin" demo --dir "$out/demo" -q >"$out/demo.txt"
page=$out/demo/report/report.html
[ -s "$page" ] || { echo "report-check: the demo wrote no $page" >&2; exit 1; }
if grep -qi '<script' "$page"; then
    echo "report-check: FAIL: $page holds a script" >&2
    exit 1
fi
if grep -Eqi '(src|href)="(https?:)?//' "$page"; then
    echo "report-check: FAIL: $page loads something from the network" >&2
    exit 1
fi

# The measurement runs in a wrapper page beside the report that shows it in an iframe of
# the phone's width and reads its layout (file:// pages may read each other only with
# --allow-file-access-from-files); the report is loaded unchanged.
probe=$out/demo/report/.check.html
cat >"$probe" <<JS
<!DOCTYPE html><html><head><meta charset="utf-8"></head><body style="margin:0">
<iframe id="page" src="report.html" style="width:${width}px;height:900px;border:0"></iframe>
<pre id="result">no result</pre>
<script>
document.getElementById('page').addEventListener('load', function () {
  var out = document.getElementById('result');
  try {
    var doc = this.contentDocument, d = doc.documentElement, b = doc.body;
    var cw = d.clientWidth, sw = Math.max(d.scrollWidth, b.scrollWidth);
    var imgs = Array.prototype.slice.call(doc.images);
    var broken = imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); })
      .map(function (i) { return i.alt || i.src.slice(0, 40); });
    var wide = Array.prototype.slice.call(doc.querySelectorAll('body *'))
      .filter(function (e) {
        var inside = e.parentElement && e.parentElement.closest('.scroll');
        return !inside && e.getBoundingClientRect().right > cw + 0.5;
      })
      .map(function (e) { return e.tagName.toLowerCase() + (e.id ? '#' + e.id : '') + (e.className ? '.' + e.className : ''); })
      .slice(0, 12);
    out.textContent = 'REPORT-CHECK clientWidth=' + cw + ' scrollWidth=' + sw + ' height=' + d.scrollHeight +
      ' images=' + imgs.length + ' broken=' + broken.length + ' [' + broken.join('; ') + ']' +
      ' wide=' + wide.length + ' [' + wide.join(' ') + ']';
  } catch (e) {
    out.textContent = 'REPORT-CHECK-ERROR ' + e;
  }
});
</script></body></html>
JS

flags=(--headless --no-sandbox --disable-gpu --hide-scrollbars --no-first-run
       --disable-extensions --disable-background-networking --mute-audio
       --run-all-compositor-stages-before-draw --virtual-time-budget=5000)
dom=$("$browser" "${flags[@]}" --allow-file-access-from-files --window-size=$width,900 \
      --dump-dom "file://$probe" 2>/dev/null || true)
rm -f "$probe"
line=$(echo "$dom" | grep -o 'REPORT-CHECK[^<]*' | head -1 || true)
case "$line" in
    "REPORT-CHECK clientWidth="*) ;;
    *) echo "report-check: FAIL: the page could not be measured: ${line:-no result}" >&2; exit 1 ;;
esac
echo "$line" | tee "$out/check.txt"
val() { echo "$line" | sed -n "s/.* $1=\([0-9]*\).*/\1/p"; }
cw=$(val clientWidth) sw=$(val scrollWidth) h=$(val height) n=$(val images) bad=$(val broken) wide=$(val wide)
for v in "$cw" "$sw" "$h" "$n" "$bad" "$wide"; do
    [[ "$v" =~ ^[0-9]+$ ]] || { echo "report-check: FAIL: could not read the measurements" >&2; exit 1; }
done

"$browser" "${flags[@]}" --window-size=$width,"$h" --screenshot="$out/report-$width.png" \
    "file://$page" >/dev/null 2>&1
[ -s "$out/report-$width.png" ] || { echo "report-check: FAIL: no screenshot" >&2; exit 1; }
echo "report-check: screenshot $out/report-$width.png ($width×$h)"

fail=0
if [ "$sw" -gt "$width" ] || [ "$sw" -gt "$cw" ]; then
    echo "report-check: FAIL: the page is $sw pixels wide at $width" >&2; fail=1
fi
if [ "$wide" -gt 0 ]; then
    echo "report-check: FAIL: elements reach beyond the width (see above)" >&2; fail=1
fi
if [ "$n" -eq 0 ] || [ "$bad" -gt 0 ]; then
    echo "report-check: FAIL: $bad of $n images broken" >&2; fail=1
fi
[ $fail = 0 ] && echo "report-check: ok: $n images, none broken; $sw of $width pixels wide"
exit $fail
