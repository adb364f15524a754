// The preview: the predicted mean path, seen from above (x, y) and from the side (x, z), with the
// scene's objects as labelled marks. Plain 2D canvas; grey where the gripper is closed.

function bounds(points) {
  let lo = [Infinity, Infinity, Infinity];
  let hi = [-Infinity, -Infinity, -Infinity];
  for (const p of points) {
    for (let i = 0; i < 3; i++) {
      lo[i] = Math.min(lo[i], p[i]);
      hi[i] = Math.max(hi[i], p[i]);
    }
  }
  return { lo, hi };
}

function view(ctx, box, points, objects, gripper, ax, ay, label) {
  const { x, y, w, h } = box;
  ctx.strokeStyle = "#d9dde3";
  ctx.strokeRect(x, y, w, h);
  ctx.fillStyle = "#6b7480";
  ctx.font = "11px system-ui, sans-serif";
  ctx.fillText(label, x + 4, y + 12);
  const all = points.concat(objects.map((o) => o.pose.slice(0, 3)));
  const { lo, hi } = bounds(all);
  const span = Math.max(hi[ax] - lo[ax], hi[ay] - lo[ay], 0.05) * 1.15;
  const cx = (lo[ax] + hi[ax]) / 2;
  const cy = (lo[ay] + hi[ay]) / 2;
  const s = Math.min(w, h) / span;
  const px = (p) => x + w / 2 + (p[ax] - cx) * s;
  const py = (p) => y + h / 2 - (p[ay] - cy) * s;
  for (const o of objects) {
    const p = o.pose.slice(0, 3);
    ctx.fillStyle = "#f0a30a";
    ctx.fillRect(px(p) - 4, py(p) - 4, 8, 8);
    ctx.fillStyle = "#1d2430";
    ctx.fillText(o.name, px(p) + 6, py(p) - 6);
  }
  ctx.lineWidth = 2;
  for (let i = 1; i < points.length; i++) {
    ctx.strokeStyle = gripper && gripper[i] < 0.5 ? "#7a7f87" : "#2f6fdb";
    ctx.beginPath();
    ctx.moveTo(px(points[i - 1]), py(points[i - 1]));
    ctx.lineTo(px(points[i]), py(points[i]));
    ctx.stroke();
  }
  if (points.length) {
    ctx.fillStyle = "#2e7d32";
    ctx.beginPath();
    ctx.arc(px(points[0]), py(points[0]), 4, 0, 2 * Math.PI);
    ctx.fill();
    ctx.fillStyle = "#c62828";
    ctx.beginPath();
    ctx.arc(px(points[points.length - 1]), py(points[points.length - 1]), 4, 0, 2 * Math.PI);
    ctx.fill();
  }
}

export function drawPreview(canvas, preview, objects) {
  const ctx = canvas.getContext("2d");
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  if (!preview || !preview.position || !preview.position.length) {
    ctx.fillStyle = "#6b7480";
    ctx.fillText("no predicted path", 10, 20);
    return;
  }
  const half = canvas.width / 2;
  const pad = 6;
  const box = (i) => ({ x: i * half + pad, y: pad, w: half - 2 * pad, h: canvas.height - 2 * pad });
  view(ctx, box(0), preview.position, objects, preview.gripper, 0, 1, "from above (x, y)");
  view(ctx, box(1), preview.position, objects, preview.gripper, 0, 2, "from the side (x, z)");
}
