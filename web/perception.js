// @ts-check
/**
 * What the camera panel and the map's landmark layer share, without the DOM: the cones'
 * colours, how a landmark is drawn and described, the detections drawn over a frame, and the
 * decoder that keeps only the newest frame.
 * @module
 */

/** @typedef {import('./protocol.js').Landmark} Landmark */
/** @typedef {import('./types.js').CameraInfo} CameraInfo */

/** The crates' edge (the server's `perception.crate_size_m` default), m. */
export const CRATE_SIZE_M = 0.15;
/** A drop-off cone as drawn on the map, radius, m. */
export const CONE_RADIUS_M = 0.05;
/** Landmarks that are not confirmed yet are drawn this opaque. */
export const TENTATIVE_ALPHA = 0.4;

/** The course's cone colours as drawn. */
export const CONE_COLOURS = /** @type {Record<string, string>} */ ({
  red: '#e2262b',
  green: '#1c9e46',
  blue: '#1f5fe0',
  yellow: '#f0c000',
});
const UNKNOWN_COLOUR = '#8a8f98';
/** A crate without a cone on it. */
export const CRATE_FILL = 'rgba(196, 150, 84, 0.35)';
const TAG_COLOUR = '#19d3ff';

/**
 * The CSS colour of a cone colour name (grey for one the page does not know).
 * @param {string | null | undefined} name
 */
export function coneColour(name) {
  return (name && CONE_COLOURS[name.toLowerCase()]) || UNKNOWN_COLOUR;
}

/**
 * A crate's tags as the course writes them: `1 & 2`.
 * @param {number[]} tagIds
 */
export function tagLabel(tagIds) {
  return tagIds.length ? tagIds.join(' & ') : '?';
}

/**
 * How the map draws a landmark at `pxPerM`: the square's or circle's half size, the 2σ circle,
 * the colours and the label. Sizes never shrink below a few pixels, so a zoomed-out map still
 * shows every landmark.
 * @param {Landmark} l
 * @param {number} pxPerM
 * @returns {{shape: 'square' | 'circle', halfPx: number, sigmaPx: number, fill: string | null, stroke: string, alpha: number, label: string}}
 */
export function landmarkStyle(l, pxPerM) {
  const alpha = l.confirmed ? 1 : TENTATIVE_ALPHA;
  const sigmaPx = Number.isFinite(l.stdM) && l.stdM > 0 ? 2 * l.stdM * pxPerM : 0;
  if (l.kind === 'cone') {
    return {
      shape: 'circle', halfPx: Math.max(CONE_RADIUS_M * pxPerM, 4), sigmaPx, fill: coneColour(l.colour),
      stroke: '#1b2230', alpha, label: '',
    };
  }
  return {
    shape: 'square', halfPx: Math.max((CRATE_SIZE_M / 2) * pxPerM, 5), sigmaPx,
    fill: l.colour ? coneColour(l.colour) : CRATE_FILL, stroke: '#3b2a12', alpha, label: tagLabel(l.tagIds),
  };
}

/**
 * A landmark as a line of the list.
 * @param {Landmark} l
 */
export function describeLandmark(l) {
  const what = l.kind === 'cone'
    ? `${l.colour ?? 'unknown'} cone`
    : `crate ${tagLabel(l.tagIds)}${l.colour ? `, ${l.colour} cone` : ''}`;
  const sigma = Number.isFinite(l.stdM) ? ` ± ${(2000 * l.stdM).toFixed(0)} mm` : '';
  const seen = `${l.sightings} sighting${l.sightings === 1 ? '' : 's'}`;
  return `${what} at (${l.x.toFixed(2)}, ${l.y.toFixed(2)}) m${sigma}, ${seen}${l.confirmed ? '' : ' (tentative)'}`;
}

/**
 * Draws what perception found over a frame drawn `scale` CSS px per image px: tag quads with
 * their ids below them (solid when the tag placed its crate, with a dot at its centre; dashed
 * when it was seen but not close or sure enough), cone boxes in their colour with the
 * confidence above them (a cone on a crate stands above its tags). Labels stay on the frame.
 * @param {CanvasRenderingContext2D} ctx
 * @param {CameraInfo} info
 * @param {number} scale
 */
export function drawDetections(ctx, info, scale) {
  const box = { w: info.width * scale, h: info.height * scale };
  ctx.font = '12px system-ui, sans-serif';
  ctx.textBaseline = 'bottom';
  ctx.lineJoin = 'round';
  for (const tag of info.tags ?? []) {
    const corners = tag.corners_px ?? [];
    if (corners.length < 3) continue;
    const placed = !!tag.crate_centre;
    ctx.strokeStyle = TAG_COLOUR;
    ctx.lineWidth = placed ? 3 : 2;
    ctx.setLineDash(placed ? [] : [5, 4]);
    ctx.beginPath();
    corners.forEach(([x, y], i) => {
      if (i === 0) ctx.moveTo(x * scale, y * scale);
      else ctx.lineTo(x * scale, y * scale);
    });
    ctx.closePath();
    ctx.stroke();
    ctx.setLineDash([]);
    const [cx, cy] = tag.center_px ?? corners[0];
    if (placed) {
      ctx.fillStyle = TAG_COLOUR;
      ctx.strokeStyle = '#fff';
      ctx.lineWidth = 2;
      ctx.beginPath();
      ctx.arc(cx * scale, cy * scale, 5, 0, 2 * Math.PI);
      ctx.fill();
      ctx.stroke();
    }
    const left = Math.min(...corners.map((c) => c[0])), bottom = Math.max(...corners.map((c) => c[1]));
    label(ctx, `tag ${tag.id}${placed ? ' · crate' : ''}`, left * scale, bottom * scale + 18, TAG_COLOUR, '#06262e', box);
  }
  for (const cone of info.cones ?? []) {
    const [x0, y0, x1, y1] = cone.bbox_px;
    const colour = coneColour(cone.colour);
    ctx.strokeStyle = colour;
    ctx.lineWidth = 2.5;
    ctx.strokeRect(x0 * scale, y0 * scale, (x1 - x0) * scale, (y1 - y0) * scale);
    if (cone.base_px) {
      const [bx, by] = cone.base_px;
      ctx.beginPath();
      ctx.moveTo(bx * scale - 5, by * scale);
      ctx.lineTo(bx * scale + 5, by * scale);
      ctx.stroke();
    }
    const on = cone.on_tag !== null && cone.on_tag !== undefined ? ` on ${cone.on_tag}` : '';
    label(ctx, `${cone.colour} ${Number(cone.confidence).toFixed(2)}${on}`, x0 * scale, y0 * scale - 3, colour,
      cone.colour === 'yellow' ? '#1b2230' : '#fff', box);
  }
}

/**
 * Text on a filled box, bottom-left at (x, y), moved inside the frame `box`.
 * @param {CanvasRenderingContext2D} ctx
 * @param {string} text
 * @param {number} x
 * @param {number} y
 * @param {string} background
 * @param {string} colour
 * @param {{w: number, h: number}} box
 */
function label(ctx, text, x, y, background, colour, box) {
  const w = ctx.measureText(text).width + 6;
  const xx = Math.max(0, Math.min(x, box.w - w));
  const yy = Math.max(15, Math.min(y, box.h));
  ctx.fillStyle = background;
  ctx.fillRect(xx, yy - 15, w, 15);
  ctx.fillStyle = colour;
  ctx.fillText(text, xx + 3, yy - 1);
}

/** A decoded image: an `ImageBitmap`, or anything with a size that can be let go. */
/** @typedef {{width: number, height: number, close: () => void}} DecodedImage */

/**
 * Decodes only the newest camera frame, and only as fast as the browser manages: a frame that
 * arrives while one is decoding is dropped, never queued. The image decoded before is closed
 * as soon as a newer one replaces it, so memory stays flat.
 * @template F the frame (the JPEG and what came with it)
 */
export class LatestFrameDecoder {
  /**
   * @param {(frame: F) => Promise<DecodedImage>} decode
   * @param {(image: DecodedImage, frame: F) => void} onDecoded
   */
  constructor(decode, onDecoded) {
    this.decode = decode;
    this.onDecoded = onDecoded;
    this.busy = false;
    this.decoded = 0;
    this.dropped = 0;
    this.failed = 0;
    /** @type {{image: DecodedImage, frame: F} | null} */
    this.current = null;
  }

  /**
   * @param {F} frame
   * @returns {boolean} false when it was dropped
   */
  offer(frame) {
    if (this.busy) {
      this.dropped++;
      return false;
    }
    this.busy = true;
    this.decode(frame).then((image) => {
      const old = this.current;
      this.current = { image, frame };
      old?.image.close();
      this.decoded++;
      this.onDecoded(image, frame);
    }, () => {
      this.failed++;
    }).finally(() => {
      this.busy = false;
    });
    return true;
  }

  /** Lets the current image go. */
  clear() {
    this.current?.image.close();
    this.current = null;
  }
}

/**
 * The browser's JPEG decoder, off the main thread where it can be.
 * @param {{jpeg: Uint8Array<ArrayBuffer>}} frame
 * @returns {Promise<DecodedImage>}
 */
export function decodeJpeg(frame) {
  return createImageBitmap(new Blob([frame.jpeg], { type: 'image/jpeg' }));
}
