// Image viewer for one scene: approx / reference / signed error, exposure, zoomed inset.
// Reads window.VL_SCENE (data.js): linear float32 RGB images, base64, rows of the
// decomposition. Keys: a = approx, r = reference, e = error, space = flip approx/reference,
// 1-4 = decomposition row, +/- = exposure.
(function () {
  "use strict";
  const S = window.VL_SCENE;
  if (!S) { throw new Error("viewer: data.js did not load"); }
  const W = S.width, H = S.height, ZOOM = 8, INSET = 24;
  const decode = (b64) => {
    const bytes = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
    return new Float32Array(bytes.buffer);
  };
  const images = {};
  for (const row of Object.keys(S.rows)) {
    images[row] = { approx: decode(S.rows[row].approx), reference: decode(S.rows[row].reference) };
  }
  const state = { row: S.default_row, which: "approx", stops: null, cx: W / 2, cy: H / 2 };
  const view = document.getElementById("view");
  const inset = document.getElementById("inset");
  view.width = W; view.height = H;
  view.style.width = Math.max(1, Math.floor(512 / Math.max(W, H))) * W + "px";
  inset.width = INSET * ZOOM; inset.height = INSET * ZOOM;
  const ctx = view.getContext("2d");
  const ictx = inset.getContext("2d");
  ictx.imageSmoothingEnabled = false;
  const srgb = (x) => (x <= 0.0031308 ? 12.92 * x : 1.055 * Math.pow(x, 1 / 2.4) - 0.055);

  function draw() {
    const row = S.rows[state.row];
    if (state.stops === null) state.stops = row.exposure;
    const a = images[state.row].approx, r = images[state.row].reference;
    const out = ctx.createImageData(W, H);
    const gain = Math.pow(2, state.stops), scale = row.error_scale;
    for (let i = 0, j = 0; i < W * H * 3; i += 3, j += 4) {
      if (state.which === "error") {
        const d = ((a[i] - r[i]) + (a[i + 1] - r[i + 1]) + (a[i + 2] - r[i + 2])) / (3 * scale);
        const t = Math.max(-1, Math.min(1, d));
        // blue (−) – white (0) – red (+)
        out.data[j] = 255 * (t > 0 ? 1 : 1 + t);
        out.data[j + 1] = 255 * (1 - Math.abs(t));
        out.data[j + 2] = 255 * (t < 0 ? 1 : 1 - t);
      } else {
        const src = state.which === "approx" ? a : r;
        for (let c = 0; c < 3; c++) {
          const x = Math.max(0, src[i + c]) * gain;
          out.data[j + c] = 255 * Math.min(1, srgb(x / (1 + x)));
        }
      }
      out.data[j + 3] = 255;
    }
    ctx.putImageData(out, 0, 0);
    const x0 = Math.max(0, Math.min(W - INSET, Math.round(state.cx - INSET / 2)));
    const y0 = Math.max(0, Math.min(H - INSET, Math.round(state.cy - INSET / 2)));
    ictx.clearRect(0, 0, inset.width, inset.height);
    ictx.drawImage(view, x0, y0, INSET, INSET, 0, 0, INSET * ZOOM, INSET * ZOOM);
    document.querySelectorAll("[data-which]").forEach((b) =>
      b.classList.toggle("active", b.dataset.which === state.which));
    document.querySelectorAll("[data-row]").forEach((b) =>
      b.classList.toggle("active", b.dataset.row === state.row));
    document.getElementById("exposure").value = state.stops;
    document.getElementById("exposure-value").textContent = state.stops.toFixed(1) + " stops";
    document.getElementById("showing").textContent =
      `${state.which} · ${state.row} · ${row.title}` +
      (state.which === "error" ? ` · scale ±${scale}` : "");
    view.dataset.state = `${state.row}:${state.which}`;
  }

  function set(key, value) { state[key] = value; if (key === "row") state.stops = null; draw(); }
  document.querySelectorAll("[data-which]").forEach((b) =>
    b.addEventListener("click", () => set("which", b.dataset.which)));
  document.querySelectorAll("[data-row]").forEach((b) =>
    b.addEventListener("click", () => set("row", b.dataset.row)));
  document.getElementById("exposure").addEventListener("input", (e) =>
    set("stops", parseFloat(e.target.value)));
  const locate = (e) => {
    const rect = view.getBoundingClientRect();
    state.cx = (e.clientX - rect.left) * W / rect.width;
    state.cy = (e.clientY - rect.top) * H / rect.height;
  };
  view.addEventListener("mousemove", (e) => { locate(e); draw(); });
  view.addEventListener("click", (e) => {
    locate(e);
    set("which", state.which === "approx" ? "reference" : "approx");
  });
  const rows = Object.keys(S.rows);
  document.addEventListener("keydown", (e) => {
    if (e.key === "a") set("which", "approx");
    else if (e.key === "r") set("which", "reference");
    else if (e.key === "e") set("which", "error");
    else if (e.key === " ") { e.preventDefault(); set("which", state.which === "approx" ? "reference" : "approx"); }
    else if (e.key >= "1" && e.key <= String(rows.length)) set("row", rows[parseInt(e.key, 10) - 1]);
    else if (e.key === "+" || e.key === "=") set("stops", state.stops + 0.5);
    else if (e.key === "-") set("stops", state.stops - 0.5);
  });
  draw();
})();
