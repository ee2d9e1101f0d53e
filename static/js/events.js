// Why: the server pushes; this module alone owns the EventSource. It drops events it has already
// seen (by sequence number), and when the stream says it dropped events (`lagged`), asks for a
// fresh snapshot (`resync`) or reconnects after a break, it tells the view to re-fetch its snapshot
// instead of trusting a gap. Views only ever see new events.

import { apiUrl } from './api.js';

const KINDS = ['started', 'open_loop_map', 'references', 'progress', 'evaluation_states', 'generation', 'ended', 'failed'];
const listeners = new Set();
let connState = 'idle';

/** Connection state for the header: 'live', 'reconnecting', 'idle'. */
export function onConnection(fn) { listeners.add(fn); fn(connState); return () => listeners.delete(fn); }
function setState(s) { connState = s; listeners.forEach((f) => f(s)); }

/**
 * Follows one campaign (`id`) or every campaign (`id == null`).
 * handlers: { onEvent(kind, data), onResync(reason) }. Returns { close() }.
 */
export function follow(id, { onEvent, onResync }) {
  const path = id == null ? '/events' : `/campaigns/${id}/events`;
  const lastSeq = new Map(); // campaign id -> last seq delivered
  let es = null;
  let opened = false;
  let closed = false;
  let retry = null;

  const deliver = (kind) => (ev) => {
    let data;
    try { data = JSON.parse(ev.data); } catch { return; }
    const cid = data.campaign_id ?? id;
    const seq = data.seq;
    if (typeof seq === 'number') {
      const last = lastSeq.get(cid);
      if (last !== undefined && seq <= last) return; // already delivered (replay after reconnect)
      lastSeq.set(cid, seq);
    }
    onEvent(kind, data);
  };

  const connect = () => {
    if (closed) return;
    es = new EventSource(apiUrl(path));
    for (const k of KINDS) es.addEventListener(k, deliver(k));
    for (const k of ['lagged', 'resync']) {
      es.addEventListener(k, (ev) => {
        let data = {};
        try { data = JSON.parse(ev.data); } catch { /* keep {} */ }
        if (typeof data.seq === 'number') lastSeq.set(data.campaign_id ?? id, data.seq);
        onResync(k);
      });
    }
    es.onopen = () => {
      setState('live');
      // After a break the server may not have kept what we missed: re-fetch the snapshot.
      if (opened) onResync('reconnect');
      opened = true;
    };
    es.onerror = () => {
      if (closed) return;
      setState('reconnecting');
      if (es.readyState === EventSource.CLOSED) {
        // The browser gave up (e.g. HTTP error or the token changed): retry ourselves.
        es.close();
        clearTimeout(retry);
        retry = setTimeout(connect, 2000);
      }
    };
  };
  connect();
  return {
    close() {
      closed = true;
      clearTimeout(retry);
      if (es) es.close();
      setState('idle');
    },
  };
}

/**
 * Follows a background job (`/sysid/{id}` or `/robust/{id}`): `onProgress(status)` with every
 * snapshot the server pushes (at most 10 a second), then `onEnd(status)` once, when it finished,
 * failed or was cancelled. Each snapshot is the whole state, so a reconnect misses nothing; if the
 * stream cannot be had at all, the status is polled instead. Returns { close() }.
 */
export function followJob(path, { onProgress, onEnd, poll }) {
  let es = null;
  let closed = false;
  let timer = null;
  let ended = false;
  const end = (s) => { if (ended || closed) return; ended = true; es?.close(); clearTimeout(timer); onEnd(s); };
  const pollOnce = async () => {
    if (closed || ended) return;
    try {
      const s = await poll();
      if (s.status === 'running') { onProgress(s); timer = setTimeout(pollOnce, 1500); } else end(s);
    } catch { timer = setTimeout(pollOnce, 3000); }
  };
  es = new EventSource(apiUrl(`${path}/events`));
  es.addEventListener('progress', (ev) => {
    let d; try { d = JSON.parse(ev.data); } catch { return; }
    if (d.status === 'running') onProgress(d);
  });
  for (const k of ['finished', 'failed', 'cancelled']) {
    // The end event is small: the full status (with the result) is fetched once.
    es.addEventListener(k, () => { es.close(); pollOnce(); });
  }
  es.onerror = () => {
    if (closed || ended) return;
    if (es.readyState === EventSource.CLOSED) { es.close(); pollOnce(); }
  };
  return { close() { closed = true; es?.close(); clearTimeout(timer); } };
}
