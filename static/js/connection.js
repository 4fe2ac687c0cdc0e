// A reconnecting websocket: derives ws/wss from the page's location, retries with backoff,
// reports its state for the page to show, and keeps an outbox of messages the server must
// acknowledge (a press by seq, "shown" by step). What is not acknowledged is sent again
// after every reconnect and whenever it has waited resend_after_ms, paced at resend_per_s so
// that a long outage's backlog never meets the server's rate limit all at once. Nothing that
// says a time overtakes a report still waiting to be resent: a new report joins the queue
// behind it, and a clock report waits until the queue is empty (whenResent), since each
// vouches that every press before its time has been sent (docs/protocol.md, Timing).
// The protocol's constants, as the server renders them into the page (app/live/protocol.py).
const PROTOCOL = JSON.parse(document.getElementById("protocol").textContent);

export class Connection {
  constructor(path, { onMessage, onState }) {
    this.url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}${path}`;
    this.onMessage = onMessage;
    this.onState = onState;
    this.outbox = new Map(); // key → {message, sentAt}
    this.resendQueue = []; // keys to send again, in order, at most resend_per_s
    this.resendTimer = null;
    this.synced = false; // this connection has had the outbox since its hello
    this.afterResends = []; // makers of messages to send once the resend queue is empty
    this.retryMs = 500;
    this.checkTimer = setInterval(() => this.resendOverdue(), PROTOCOL.resend_after_ms / 2);
    this.stopped = false;
    this.open();
  }

  open() {
    this.synced = false;
    this.onState("connecting");
    const socket = new WebSocket(this.url);
    this.socket = socket;
    socket.addEventListener("open", () => {
      this.retryMs = 500;
      this.onState("open");
    });
    socket.addEventListener("message", (event) => {
      let message;
      try { message = JSON.parse(event.data); } catch { return; }
      if (message.type === "ack") this.acknowledge(message);
      if (message.type === "run_end") this.runEnded(message.phase);
      // "shown" reports are acknowledged in the acks of whatever message comes next
      if (Array.isArray(message.acks)) for (const ack of message.acks) this.acknowledge(ack);
      this.onMessage(message);
    });
    socket.addEventListener("close", (event) => {
      if (this.socket !== socket) return;
      if (this.stopped || PROTOCOL.final_close_codes.includes(event.code)) {
        this.onState(this.stopped ? "done" : "closed");
        return;
      }
      this.onState("closed");
      setTimeout(() => this.open(), this.retryMs);
      this.retryMs = Math.min(this.retryMs * 2, 5000);
    });
  }

  // After a connection's hello: everything unacknowledged, in the order it was first sent.
  resendOutbox() {
    this.synced = true;
    this.queueResends([...this.outbox.keys()]);
  }

  // Reports that have waited for their acknowledgement longer than resend_after_ms.
  resendOverdue() {
    const now = performance.now();
    const overdue = [...this.outbox].filter(([, e]) => now - e.sentAt >= PROTOCOL.resend_after_ms);
    this.queueResends(overdue.map(([key]) => key));
  }

  // The queue is kept in the outbox's order (the order first sent), whatever was queued when.
  queueResends(keys) {
    const queued = new Set([...this.resendQueue, ...keys]);
    this.resendQueue = [...this.outbox.keys()].filter((key) => queued.has(key));
    if (this.resendTimer === null) this.drainResends();
  }

  drainResends() {
    this.resendTimer = null;
    // again after the next hello
    if (!this.synced || !this.socket || this.socket.readyState !== WebSocket.OPEN) return;
    while (this.resendQueue.length) {
      const entry = this.outbox.get(this.resendQueue.shift());
      if (entry === undefined) continue; // acknowledged meanwhile
      entry.sentAt = performance.now();
      this.sendNow(entry.message);
      this.resendTimer = setTimeout(() => this.drainResends(), 1000 / PROTOCOL.resend_per_s);
      return;
    }
    const waiting = this.afterResends;
    this.afterResends = [];
    for (const make of waiting) this.sendMade(make);
  }

  // Send the message make() returns (none if it returns null) once every report queued for
  // resending has gone: at once if none is.
  whenResent(make) {
    if (this.synced && this.resendQueue.length === 0) this.sendMade(make);
    else this.afterResends.push(make);
  }

  sendMade(make) {
    const message = make();
    if (message !== null) this.send(message);
  }

  acknowledge(ack) {
    if (ack.seq !== undefined) this.outbox.delete(`press:${ack.seq}`);
    if (ack.shown !== undefined) this.outbox.delete(`shown:${ack.phase}:${ack.shown}`);
  }

  // A run's end answers the page's "stopped" report for it.
  runEnded(phase) { this.outbox.delete(`stopped:${phase}`); }

  send(message) { this.sendNow({ v: PROTOCOL.version, ...message }); }

  sendReliably(key, message) {
    const full = { v: PROTOCOL.version, ...message };
    this.outbox.set(key, { message: full, sentAt: performance.now() });
    if (!this.synced) return; // the next hello's resendOutbox sends it, in order
    if (this.resendQueue.length) this.queueResends([key]);
    else this.sendNow(full);
  }

  sendNow(message) {
    if (this.socket && this.socket.readyState === WebSocket.OPEN) this.socket.send(JSON.stringify(message));
  }

  stop() {
    this.stopped = true;
    clearInterval(this.checkTimer);
    if (this.socket) this.socket.close(1000);
  }
}
