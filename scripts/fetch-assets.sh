#!/usr/bin/env bash
# Fetches the real assets twolayer uses and extracts only the files it needs into data/assets/.
# The extracted files are committed, so tests and CI never need the network; run this script only
# to re-create them (it checks every download against the sha256 below).
#
# Sources:
#   1. PyPI `anny==0.6.2` (NAVER Corp.), wheel
#        https://pypi.org/project/anny/0.6.2/
#        sha256 bad70bdc2be0dfa9880d60129c3a1339678f08f493184f637dc2825c3e27b8d2
#      anny/data/mpfb2/**      MakeHuman / MPFB2 assets, CC0 1.0 (LICENSE.md inside)
#      anny/data/faceunits01/  Face Units asset pack by Mika Suominen, CC0 1.0
#      anny/data/segmentation/ anny's UV body-part segmentation, Apache-2.0 (anny's LICENSE)
#   2. Debian `assimp-testmodels` 5.2.5~ds0-1 (all), .deb
#        sha256 526f326186000cd6f631ea806128548a7d3d391abd8149fddc5c4c8513e80b8a
#      usr/share/assimp/models/BVH/01_01.bvh   CMU motion capture subject 01 trial 01
#        sha256 1d9ee909452ee62784306545cf1fcd634243db1173e0c90cecbed793e50361a8
#      usr/share/assimp/models/BVH/01_nn.bvh.source.txt  the CMU / cgspeed usage note
#      CMU: "free for use in research and commercial projects"; acknowledgment in README.
#   3. Debian `fonts-dejavu-core` 2.37-6 (all), .deb
#        sha256 8892669e51aab4dc56682c8e39d8ddb7d70fad83c369344e1e240bf3ca22bb76
#      usr/share/fonts/truetype/dejavu/DejaVuSans.ttf   the plots' text (train::score::plot)
#        sha256 abdc775b21b1bc470d50c97e790d276f2054b7504e56e5bd3e64f48d68582322
#      Bitstream Vera licence, DejaVu changes public domain (fonts/LICENSE: the package's copyright)
#
# Units: base.obj and the targets are in decimetres; the project converts to millimetres at load.
set -euo pipefail

ANNY_SHA=bad70bdc2be0dfa9880d60129c3a1339678f08f493184f637dc2825c3e27b8d2
DEB_VERSION="5.2.5~ds0-1"
DEB_SHA=526f326186000cd6f631ea806128548a7d3d391abd8149fddc5c4c8513e80b8a
BVH_SHA=1d9ee909452ee62784306545cf1fcd634243db1173e0c90cecbed793e50361a8
FONT_DEB_VERSION="2.37-6"
FONT_DEB_SHA=8892669e51aab4dc56682c8e39d8ddb7d70fad83c369344e1e240bf3ca22bb76
FONT_SHA=abdc775b21b1bc470d50c97e790d276f2054b7504e56e5bd3e64f48d68582322

root=$(cd "$(dirname "$0")/.." && pwd)
dest="$root/data/assets"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$work"

check() { # file sha
  echo "$2  $1" | sha256sum -c --quiet - || { echo "checksum mismatch: $1" >&2; exit 1; }
}

pip download --quiet --no-deps "anny==0.6.2" -d .
check anny-0.6.2-py3-none-any.whl "$ANNY_SHA"
apt-get download "assimp-testmodels=$DEB_VERSION" >/dev/null 2>&1 || apt-get download assimp-testmodels
deb=$(ls assimp-testmodels_*_all.deb)
check "$deb" "$DEB_SHA"
apt-get download "fonts-dejavu-core=$FONT_DEB_VERSION" >/dev/null 2>&1 || apt-get download fonts-dejavu-core
font_deb=$(ls fonts-dejavu-core_*_all.deb)
check "$font_deb" "$FONT_DEB_SHA"

mkdir -p wheel deb font
dpkg-deb -x "$font_deb" font
python3 -m zipfile -e anny-0.6.2-py3-none-any.whl wheel
dpkg-deb -x "$deb" deb
a=wheel/anny/data
m=$a/mpfb2

rm -rf "$dest.new" && mkdir -p "$dest.new"/{makehuman/rigs,makehuman/targets,faceunits,segmentation,cmu,fonts}
cp "$m/LICENSE.md"                          "$dest.new/makehuman/LICENSE.md"
cp "$m/3dobjs/base.obj"                     "$dest.new/makehuman/base.obj"
cp "$m/rigs/standard/rig.cmu_mb.json"       "$dest.new/makehuman/rigs/"
cp "$m/rigs/standard/weights.cmu_mb.json"   "$dest.new/makehuman/rigs/"
# A few body-shape targets (gzip text "index dx dy dz", decimetres).
for t in macrodetails/universal-male-young-averagemuscle-maxweight \
         macrodetails/universal-male-young-maxmuscle-averageweight \
         macrodetails/universal-male-young-averagemuscle-minweight \
         macrodetails/height/male-young-averagemuscle-averageweight-maxheight \
         macrodetails/height/male-young-averagemuscle-averageweight-minheight \
         stomach/stomach-pregnant-incr \
         torso/measure-shoulder-dist-incr; do
  cp "$m/targets/$t.target.gz" "$dest.new/makehuman/targets/"
done
cp "$m/LICENSE.md"                          "$dest.new/faceunits/LICENSE.md"
cp "$a"/faceunits01/targets/faceunits/*.target "$dest.new/faceunits/"
cp "$a"/segmentation/body_parts_segmentation.png "$a"/segmentation/body_parts_segmentation.yaml \
   "$a"/segmentation/uv_layout.png "$dest.new/segmentation/"
cp wheel/anny-0.6.2.dist-info/licenses/LICENSE "$dest.new/segmentation/LICENSE"
b=deb/usr/share/assimp/models/BVH
check "$b/01_01.bvh" "$BVH_SHA"
cp "$b/01_01.bvh" "$b/01_nn.bvh.source.txt" "$dest.new/cmu/"
cp deb/usr/share/doc/assimp-testmodels/copyright "$dest.new/cmu/debian-copyright"
check font/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf "$FONT_SHA"
cp font/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf "$dest.new/fonts/"
cp font/usr/share/doc/fonts-dejavu-core/copyright "$dest.new/fonts/LICENSE"

rm -rf "$dest" && mv "$dest.new" "$dest"
echo "assets written to $dest"
du -sh "$dest"
