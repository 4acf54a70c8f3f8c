# The σ map of `dme estimate --units sigma` converted back to radii by the σ ↔ r table of src/psf.rs
# (piecewise linear; beyond σ(6 px), r = 6 + 2(σ − σ₆)), against the radius map. No dependencies:
#   python3 tools/sigma_round_trip.py src/psf.rs sigma.npy radius.npy
import re, struct, sys
def npy(path):
    b = open(path, 'rb').read()
    n = struct.unpack('<H', b[8:10])[0]
    header = b[10:10 + n].decode()
    assert "'<f4'" in header and 'False' in header, header
    h, w = map(int, re.search(r'\((\d+), (\d+)\)', header).groups())
    return struct.unpack('<%df' % (h * w), b[10 + n:10 + n + 4 * h * w])
src = open(sys.argv[1]).read()
table = [tuple(map(float, p)) for p in re.findall(r'\((\d\.\d+), (\d\.\d+)\)', src[src.index('SIGMA_TO_RADIUS'):])][:23]
def to_radius(s):
    if s <= table[0][0]: return table[0][1]
    if s > table[-1][0]: return 6.0 + 2.0 * (s - table[-1][0])
    for (s0, r0), (s1, r1) in zip(table, table[1:]):
        if s <= s1: return r0 + (s - s0) / (s1 - s0) * (r1 - r0)
sigma, radius = npy(sys.argv[2]), npy(sys.argv[3])
d = [abs(to_radius(s) - r) for s, r in zip(sigma, radius)]
big = sum(r > 6 for r in radius)
print(f'{len(d)} pixels ({big} beyond 6 px): max |Δr| {max(d):.2e} px, mean {sum(d)/len(d):.2e} px')
