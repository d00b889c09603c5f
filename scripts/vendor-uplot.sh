#!/usr/bin/env bash
# Refresh the uPlot copy the live view ships (src/f110nav/view/static/vendor/uplot), from the npm
# registry: `bash scripts/vendor-uplot.sh [VERSION]`. Run by a maintainer, never at install time.
set -euo pipefail
cd "$(dirname "$0")/.."
version=${1:-1.6.32}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
(cd "$work" && npm pack --silent "uplot@$version" >/dev/null && tar xzf uplot-*.tgz)
target=src/f110nav/view/static/vendor/uplot
cp "$work/package/dist/uPlot.iife.min.js" "$work/package/dist/uPlot.min.css" "$work/package/LICENSE" "$target/"
sed -i "1s/^uPlot [0-9.]*/uPlot $version/; s/uplot@[0-9.]*/uplot@$version/" "$target/README.txt"
echo "uPlot $version in $target"
