#!/usr/bin/env bash
# The Debian package of ctmesh, built and checked: builds the release binary, generates the
# man pages (`ctmesh man --dir`) and the bash, zsh and fish completions (`ctmesh completions`)
# from that binary into target/package-deb/, so the package's can never differ from its
# --help; packages them with cargo-deb ([package.metadata.deb] in Cargo.toml); lists the
# .deb's contents and control fields with dpkg-deb and checks every file is there; installs it
# with dpkg -i and runs `ctmesh demo` with the installed /usr/bin/ctmesh in a temporary folder.
#
#   scripts/package-deb.sh               build, check, install (as root, or through sudo), run
#   scripts/package-deb.sh --no-install  build and check only
#
# Needs cargo, a C compiler and dpkg-deb (Debian or Ubuntu); cargo-deb is installed with
# `cargo install cargo-deb --locked` when missing. The package stays installed afterwards:
# `dpkg -r ctmesh` removes it.
set -euo pipefail
cd "$(dirname "$0")/.."

install=1
case "${1:-}" in
    "") ;;
    --no-install) install=0 ;;
    *) echo "usage: scripts/package-deb.sh [--no-install]" >&2; exit 2 ;;
esac

die() { echo "package-deb.sh: $*" >&2; exit 1; }
command -v dpkg-deb >/dev/null || die "dpkg-deb not found: a Debian or Ubuntu system is needed"
if ! cargo deb --version >/dev/null 2>&1; then
    echo "== cargo install cargo-deb"
    cargo install cargo-deb --locked
fi
echo "cargo-deb: $(cargo deb --version)"

echo "== cargo build --release --locked"
cargo build --release --locked
bin="${CARGO_TARGET_DIR:-target}/release/ctmesh"
echo "built: $("$bin" --version)"

# Generated from the binary just built; the paths are the ones [package.metadata.deb] names.
gen=target/package-deb
rm -rf "$gen"
mkdir -p "$gen/completions"
"$bin" man --dir "$gen/man" >/dev/null
"$bin" completions bash >"$gen/completions/ctmesh.bash"
"$bin" completions zsh >"$gen/completions/_ctmesh"
"$bin" completions fish >"$gen/completions/ctmesh.fish"

echo "== cargo deb --no-build"
deb=$(cargo deb --no-build | tail -n 1)
[ -f "$deb" ] || die "cargo deb did not name a package file (got '$deb')"
echo "package: $deb"
echo "size: $(stat -c %s "$deb") bytes ($(du -h "$deb" | cut -f1))"

echo "== dpkg-deb -I"
dpkg-deb -I "$deb"
echo "== dpkg-deb -c"
listing=$(dpkg-deb -c "$deb")
echo "$listing"

# Every file the package must carry, man pages as cargo-deb compresses them.
expected=(
    ./usr/bin/ctmesh
    ./usr/share/bash-completion/completions/ctmesh
    ./usr/share/zsh/vendor-completions/_ctmesh
    ./usr/share/fish/vendor_completions.d/ctmesh.fish
    ./usr/share/doc/ctmesh/README.md
    ./usr/share/doc/ctmesh/CHANGELOG.md
    ./usr/share/doc/ctmesh/LICENSE-MIT
    ./usr/share/doc/ctmesh/LICENSE-APACHE
    ./usr/share/doc/ctmesh/copyright
)
for page in "$gen"/man/*.1; do
    expected+=("./usr/share/man/man1/$(basename "$page").gz")
done
missing=0
for f in "${expected[@]}"; do
    if ! awk '{print $6}' <<<"$listing" | grep -qxF "$f"; then
        echo "missing from the package: $f" >&2
        missing=1
    fi
done
[ "$missing" = 0 ] || die "the package lacks files (above)"
echo "all ${#expected[@]} expected files are in the package"

if [ "$install" = 0 ]; then
    exit 0
fi

echo "== dpkg -i"
if [ "$(id -u)" = 0 ]; then
    dpkg -i "$deb"
elif command -v sudo >/dev/null; then
    sudo dpkg -i "$deb"
else
    die "installing needs root or sudo (or run with --no-install)"
fi
dpkg -s ctmesh | grep -E '^(Package|Status|Version|Installed-Size):'

installed=/usr/bin/ctmesh
echo "installed: $("$installed" --version)"
[ "$("$installed" --version)" = "$("$bin" --version)" ] || die "the installed binary is not the one built"
if command -v man >/dev/null; then
    echo "man -w ctmesh ctmesh-extract: $(man -w ctmesh ctmesh-extract | tr '\n' ' ')"
fi
bash -c 'source /usr/share/bash-completion/completions/ctmesh && complete -p ctmesh'

echo "== ctmesh demo (installed binary, temporary folder)"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
(cd "$tmp" && "$installed" demo)
echo "-- files written:"
(cd "$tmp" && ls -l ctmesh-demo)
echo "== done: $deb installed and its demo run (remove with: dpkg -r ctmesh)"
