// The participant's timeline: high-resolution seconds since the epoch, continuous across
// page reloads (performance.timeOrigin + performance.now()). Credit assignment uses it.
export const participantTime = (highRes = performance.now()) => (performance.timeOrigin + highRes) / 1000;
