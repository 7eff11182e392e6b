// The report page's pixel viewer (inlined by ssrtruth.report.write_html; no network, no library).
//
// Reads two JSON blocks: #viewer-config (image size, zoom, each method's layers: which <img> of the
// page and which column of it, class names and colours, the variants) and #viewer-data
// (ssrtruth.viewer.pack_viewer: zlib-compressed little-endian typed arrays, base64). Draws the chosen
// layer of the chosen method on a canvas at the render's resolution, the truth over its left part when
// the slider is moved, and writes what the hovered pixel holds into the readout.
(function () {
  "use strict";
  const root = document.getElementById("viewer");
  const configNode = document.getElementById("viewer-config");
  if (!root || !configNode) {
    return;
  }
  const config = JSON.parse(configNode.textContent);
  const dataNode = document.getElementById("viewer-data");
  const packed = dataNode ? JSON.parse(dataNode.textContent) : null;
  const W = config.width, H = config.height;
  const canvas = root.querySelector("canvas");
  const context = canvas.getContext("2d");
  const slider = root.querySelector("input.split");
  const status = root.querySelector(".status");
  let method = 0, layer = 0, split = 0, arrays = null, rank = null, last = null;

  canvas.width = W;
  canvas.height = H;
  canvas.style.width = (W * config.zoom) + "px";
  canvas.style.height = (H * config.zoom) + "px";
  context.imageSmoothingEnabled = false;

  // ------------------------------------------------------------ drawing
  function drawLayer(entry) {
    const image = document.getElementById(entry.image);
    if (!image) {
      return false;
    }
    if (!image.complete || !image.naturalWidth) {
      image.addEventListener("load", draw, { once: true });
      return false;
    }
    context.drawImage(image, entry.x, 0, W, H, 0, 0, W, H);
    return true;
  }

  function draw() {
    const chosen = config.methods[method];
    const entry = chosen.layers[layer];
    context.clearRect(0, 0, W, H);
    const drawn = drawLayer(entry);
    if (split > 0 && layer !== 0) {
      context.save();
      context.beginPath();
      context.rect(0, 0, Math.round(split * W), H);
      context.clip();
      drawLayer(chosen.layers[0]);
      context.restore();
    }
    canvas.dataset.method = chosen.name;
    canvas.dataset.layer = entry.key;
    canvas.dataset.drawn = drawn ? "yes" : "no";
    root.querySelectorAll("button[data-layer]").forEach(function (button) {
      button.setAttribute("aria-pressed", String(Number(button.dataset.layer) === layer));
    });
    root.querySelectorAll("button[data-method]").forEach(function (button) {
      button.setAttribute("aria-pressed", String(Number(button.dataset.method) === method));
    });
    root.querySelector(".shown").textContent = chosen.label + ": " + entry.label;
    if (last) {
      readout(last[0], last[1]);
    }
  }

  function choose(newMethod, newLayer) {
    const count = config.methods.length;
    method = ((newMethod % count) + count) % count;
    const layers = config.methods[method].layers.length;
    layer = ((newLayer % layers) + layers) % layers;
    draw();
  }

  root.addEventListener("click", function (event) {
    const button = event.target.closest("button");
    if (!button) {
      return;
    }
    if (button.dataset.layer !== undefined) {
      choose(method, Number(button.dataset.layer));
    } else if (button.dataset.method !== undefined) {
      choose(Number(button.dataset.method), layer);
    }
  });
  root.addEventListener("keydown", function (event) {
    const moves = { ArrowRight: [0, 1], ArrowLeft: [0, -1], ArrowDown: [1, 0], ArrowUp: [-1, 0] };
    if (moves[event.key]) {
      choose(method + moves[event.key][0], layer + moves[event.key][1]);
      event.preventDefault();
    } else if (event.key === "t") {
      choose(method, 0);
    }
  });
  if (slider) {
    slider.addEventListener("input", function () {
      split = Number(slider.value) / 100;
      draw();
    });
  }

  // ------------------------------------------------------------ per-pixel data
  async function inflate(text) {
    const binary = atob(text);
    const bytes = new Uint8Array(binary.length);
    for (let i = 0; i < binary.length; i++) {
      bytes[i] = binary.charCodeAt(i);
    }
    const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("deflate"));
    return new Uint8Array(await new Response(stream).arrayBuffer());
  }

  const TYPES = { uint8: Uint8Array, uint16: Uint16Array, int16: Int16Array, int32: Int32Array, float32: Float32Array };

  async function unpack(blob) {
    const Type = TYPES[blob.dtype];
    const size = Type.BYTES_PER_ELEMENT;
    let bytes = await inflate(blob.data);
    if (blob.planes) {
      const n = blob.length, full = new Uint8Array(n * size);
      blob.planes.forEach(function (plane, k) {
        const offset = k * n;
        for (let i = 0; i < n; i++) {
          full[i * size + plane] = bytes[offset + i];
        }
      });
      bytes = full;
    }
    return new Type(bytes.buffer, bytes.byteOffset, blob.length);
  }

  async function load() {
    if (!packed) {
      status.textContent = "no per-pixel data";
      status.dataset.state = "none";
      return;
    }
    const blobs = await Promise.all(packed.blobs.map(unpack));
    const reflective = blobs[packed.reflective];
    rank = new Int32Array(reflective.length);
    let count = 0;
    for (let i = 0; i < reflective.length; i++) {
      rank[i] = reflective[i] ? count++ : -1;
    }
    arrays = { truthHit: blobs[packed.truth_hit], methods: {} };
    Object.entries(packed.methods).forEach(function ([name, entry]) {
      const errors = {};
      Object.entries(entry.errors).forEach(function ([variant, index]) {
        errors[variant] = blobs[index];
      });
      arrays.methods[name] = {
        code: blobs[entry.code],
        ssrHit: entry.ssr_hit === null ? null : blobs[entry.ssr_hit],
        steps: entry.steps === null ? null : blobs[entry.steps],
        errors: errors,
      };
    });
    status.textContent = "hover a pixel to read it";
    status.dataset.state = "ready";
    if (last) {
      readout(last[0], last[1]);
    }
  }

  // ------------------------------------------------------------ readout
  const MISSING = "\u2013";

  function field(name, text, variant) {
    const selector = variant === undefined ? '[data-field="' + name + '"]'
      : '[data-field="' + name + '"][data-variant="' + variant + '"]';
    root.querySelectorAll(selector).forEach(function (node) {
      node.textContent = text;
    });
  }

  function pixelText(pairs, k, missing) {
    const x = pairs[2 * k], y = pairs[2 * k + 1];
    return x === packed.no_pixel ? missing : "(" + x + ", " + y + ")";
  }

  function readout(x, y) {
    last = [x, y];
    field("pixel", "(" + x + ", " + y + ")");
    if (!arrays) {
      return;
    }
    const name = config.methods[method].name;
    const data = arrays.methods[name];
    const index = y * W + x;
    const k = rank[index];
    const code = data ? data.code[index] : 0;
    const known = config.classes[String(code)];
    field("class", known ? known[0] : String(code));
    const swatch = root.querySelector('[data-field="swatch"]');
    if (swatch) {
      swatch.style.background = known ? known[1] : "transparent";
    }
    if (k < 0 || !data) {
      ["truth-hit", "ssr-hit", "steps"].forEach(function (item) { field(item, MISSING); });
      config.variants.forEach(function (variant) { field("error", MISSING, variant[0]); });
      return;
    }
    field("truth-hit", pixelText(arrays.truthHit, k, "not on screen"));
    field("ssr-hit", data.ssrHit ? pixelText(data.ssrHit, k, "no hit") : MISSING);
    field("steps", data.steps ? String(data.steps[k]) : MISSING);
    config.variants.forEach(function (variant) {
      const values = data.errors[variant[0]];
      field("error", values ? Number(values[k]).toPrecision(3) : MISSING, variant[0]);
    });
  }

  canvas.addEventListener("mousemove", function (event) {
    const box = canvas.getBoundingClientRect();
    const x = Math.min(W - 1, Math.max(0, Math.floor((event.clientX - box.left) * W / box.width)));
    const y = Math.min(H - 1, Math.max(0, Math.floor((event.clientY - box.top) * H / box.height)));
    readout(x, y);
  });

  draw();
  load().catch(function (error) {
    status.textContent = "could not read the per-pixel data: " + error;
    status.dataset.state = "failed";
    console.error(error);
  });
}());
