// The page's one way to the server: JSON over fetch and the event socket, with the token when
// the server requires one (taken from ?token= once, then kept out of the address bar).

const params = new URLSearchParams(window.location.search);
const token = params.get("token");
if (token !== null) {
  params.delete("token");
  const rest = params.toString();
  window.history.replaceState(null, "", window.location.pathname + (rest ? "?" + rest : ""));
}

function headers(extra = {}) {
  const h = { ...extra };
  if (token) h["Authorization"] = "Bearer " + token;
  return h;
}

async function parse(res) {
  let body;
  try {
    body = await res.json();
  } catch (err) {
    body = { ok: false, error: `${res.status} ${res.statusText}` };
  }
  if (!res.ok) {
    const e = new Error(body.error || `${res.status} ${res.statusText}`);
    e.body = body;
    e.status = res.status;
    throw e;
  }
  return body;
}

export async function getJSON(path) {
  return parse(await fetch(path, { headers: headers() }));
}

export async function postJSON(path, body) {
  return parse(
    await fetch(path, {
      method: "POST",
      headers: headers({ "Content-Type": "application/json" }),
      body: JSON.stringify(body),
    }),
  );
}

// The live events: onFrame(frame) for each; reconnects after a second when the socket closes.
// Returns { send(obj) -> bool (false: the socket is not open), isOpen(), close() }: the page also
// sends on it what must not wait for an HTTP request (the e-stop, the jog pushes).
export function connectEvents(onFrame, onStatus) {
  const proto = window.location.protocol === "https:" ? "wss:" : "ws:";
  const url = `${proto}//${window.location.host}/ws` + (token ? `?token=${encodeURIComponent(token)}` : "");
  let ws;
  const open = () => {
    ws = new WebSocket(url);
    ws.onopen = () => onStatus(true);
    ws.onmessage = (ev) => {
      let frame;
      try {
        frame = JSON.parse(ev.data);
      } catch (err) {
        return;
      }
      onFrame(frame);
    };
    ws.onclose = () => {
      onStatus(false);
      setTimeout(open, 1000);
    };
    ws.onerror = () => {};
  };
  open();
  const isOpen = () => !!ws && ws.readyState === WebSocket.OPEN;
  return {
    isOpen,
    send: (obj) => {
      if (!isOpen()) return false;
      ws.send(JSON.stringify(obj));
      return true;
    },
    close: () => ws && ws.close(),
  };
}
