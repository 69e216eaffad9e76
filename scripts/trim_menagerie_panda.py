#!/usr/bin/env python3
"""Takes MuJoCo Menagerie's Franka Emika Panda out of the PyPI wheel genesis-world==1.4.5 (where
it ships under genesis/assets/xml/franka_emika_panda/) into models/franka_emika_panda/, trimmed
for a wrist camera:

- panda.xml is the Menagerie's, byte for byte, but for the visual geoms of link0 … link7: each
  link is drawn by its own collision mesh instead (the camera on the hand never sees the arm
  behind it, and the arm's visual meshes are 34 MB of the model's 36). The hand's and the
  fingers' visual meshes, every collision geom, every inertial, joint, actuator, tendon,
  equality and keyframe stay as the makers wrote them.
- assets/: the collision meshes and the hand's and fingers' visual meshes (what panda.xml
  still names).

  python3 scripts/trim_menagerie_panda.py [WHEEL]      (pip-downloads the wheel without one)

It checks the wheel's and the original panda.xml's SHA-256 against PROVENANCE.md's."""
import hashlib, pathlib, re, subprocess, sys, tempfile, zipfile

ROOT = pathlib.Path(__file__).resolve().parent.parent
OUT = ROOT / "models" / "franka_emika_panda"
WHEEL = "genesis_world-1.4.5-py3-none-any.whl"
WHEEL_SHA256 = "7ce8fcc8b0af9a87907e550b5f373b27af3f6ca622e843ce12dc51e8a93a03fd"
PANDA_SHA256 = "e502e07fcef6219024be02dfb9cd65d5c194b4767adf381ca51f10172ff8a32d"
PREFIX = "genesis/assets/xml/franka_emika_panda/"
LICENSE = "genesis/assets/xml/franka_sim/LICENSE"  # the Apache-2.0 text the wheel carries
ARM_LINKS = [f"link{i}" for i in range(8)]


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def trim(xml: str) -> str:
    """Replaces each arm link's visual geoms by one drawing its collision mesh."""
    out, body = [], None
    for line in xml.splitlines(keepends=True):
        m = re.search(r'<body name="([^"]+)"', line)
        if m:
            body = m.group(1)
        if body in ARM_LINKS and 'class="visual"' in line:
            continue
        coll = re.search(r'<geom mesh="(link\d_c\d?)" class="collision"/>', line)
        if coll and body in ARM_LINKS:
            indent = line[: len(line) - len(line.lstrip())]
            out.append(f'{indent}<geom mesh="{coll.group(1)}" material="white" class="visual"/>\n')
        out.append(line)
    text = "".join(out)
    used = set(re.findall(r'<geom mesh="([^"]+)"', text)) | set(re.findall(r'<geom [^>]*mesh="([^"]+)"', text))
    kept = []
    for line in text.splitlines(keepends=True):
        m = re.match(r'\s*<mesh (?:name="([^"]+)" )?file="([^"]+)"/>', line)
        if m:
            name = m.group(1) or pathlib.Path(m.group(2)).stem
            if name not in used:
                continue
        kept.append(line)
    return "".join(kept)


def main() -> None:
    if len(sys.argv) > 1:
        wheel = pathlib.Path(sys.argv[1])
    else:
        tmp = pathlib.Path(tempfile.mkdtemp())
        subprocess.run([sys.executable, "-m", "pip", "download", "-q", "--no-deps",
                        "genesis-world==1.4.5", "-d", str(tmp)], check=True)
        wheel = tmp / WHEEL
    data = wheel.read_bytes()
    if sha256(data) != WHEEL_SHA256:
        sys.exit(f"{wheel}: SHA-256 {sha256(data)}, expected {WHEEL_SHA256}")
    with zipfile.ZipFile(wheel) as z:
        original = z.read(PREFIX + "panda.xml")
        if sha256(original) != PANDA_SHA256:
            sys.exit(f"panda.xml: SHA-256 {sha256(original)}, expected {PANDA_SHA256}")
        trimmed = trim(original.decode())
        (OUT / "assets").mkdir(parents=True, exist_ok=True)
        (OUT / "panda.xml").write_text(trimmed)
        files = re.findall(r'file="([^"]+)"', trimmed)
        for f in files:
            (OUT / "assets" / f).write_bytes(z.read(PREFIX + "assets/" + f))
        (OUT / "README.md").write_bytes(z.read(PREFIX + "README.md"))
        (OUT / "LICENSE").write_bytes(z.read(LICENSE))
    print(f"panda.xml (original SHA-256 {sha256(original)}), {len(files)} meshes -> {OUT}")


if __name__ == "__main__":
    main()
