// The channel table of proto/SPEC.md §5: unit, I/P range and group per FAP.

/** FAP → {unit, irange, prange, group}; group 0 head, 1 mouth, 2 eyes, 3 brows. */
export const CHANNELS = new Map([
  [50, ['AU', 1860, 600, 0]], [71, ['AU', 1860, 600, 0]],
  [69, ['ES', 8191, 2047, 0]], [70, ['ES', 8191, 2047, 0]],
  [49, ['AU', 1860, 600, 0]], [48, ['AU', 1860, 600, 0]],
  [51, ['MNS', 600, 180, 1]], [52, ['MNS', 1860, 600, 1]],
  [53, ['MW', 600, 180, 1]], [54, ['MW', 600, 180, 1]],
  [59, ['MNS', 600, 180, 1]], [60, ['MNS', 600, 180, 1]],
  [15, ['MW', 1080, 360, 1]], [72, ['MW', 1080, 360, 1]],
  [19, ['IRISD', 1080, 600, 2]], [20, ['IRISD', 1080, 600, 2]],
  [21, ['IRISD', 600, 240, 2]], [22, ['IRISD', 600, 240, 2]],
  [73, ['ES', 600, 240, 2]], [74, ['ES', 600, 240, 2]],
  [75, ['ES', 600, 240, 2]], [76, ['ES', 600, 240, 2]],
  [31, ['ENS', 900, 360, 3]], [32, ['ENS', 900, 360, 3]],
  [35, ['ENS', 900, 360, 3]], [36, ['ENS', 900, 360, 3]],
  [37, ['ES', 900, 300, 3]], [38, ['ES', 900, 300, 3]],
  [77, ['ES', 900, 300, 3]], [78, ['ES', 900, 300, 3]],
].map(([fap, [unit, irange, prange, group]]) => [fap, { unit, irange, prange, group }]));

/** Unit of a FAP (FAPs outside the table count in ES, as in crates/fap). */
export function unitOf(fap) {
  return CHANNELS.get(fap)?.unit ?? 'ES';
}
