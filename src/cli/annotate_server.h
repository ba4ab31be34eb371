#pragma once
// The annotation page of `pace data annotate --serve`: a local HTTP server (127.0.0.1 only)
// with one HTML page (no external assets) that shows an episode's camera frames, lets a
// person mark phase boundaries and saves them in the boundaries format of
// targets/phase_annotation.h, and on request writes them into a store.
//
// Other web pages in the user's browser can reach 127.0.0.1 too, so no request is trusted:
// every one must carry the run's random token (from the printed address; the page sends it as
// the X-Pace-Token header, its <img> frames as ?token=) and name 127.0.0.1:PORT or
// localhost:PORT as its Host; a POST must be Content-Type: application/json, from the page's
// own origin when it names one, at most 8 MiB. Anything else is refused (403, 413 for a body
// too large) before it is routed: nothing is read or changed.
//
//   GET  /?token=...            the page
//   GET  /api/session           the store's episodes, their cameras and current boundaries
//   GET  /api/frame?episode=demo_0&t=12&camera=agentview_rgb   one frame as PNG
//   GET  /api/signal?episode=demo_0   obs/proprio (or obs/state) for stores without cameras
//   POST /api/save              body: the boundaries JSON (plus "write_store": true|false); the
//                               boundaries file and the store are both written or neither
//   POST /api/quit              stops the server
#include <string>

namespace pace::cli {

struct AnnotateServeOptions {
  std::string store;       // episode store to annotate
  std::string boundaries;  // where the page saves (.csv or .json); loaded first when it exists
  std::string out;         // where "write into the store" writes (may be `store` itself)
  int port = 8080;         // 0: any free port (the URL printed says which)
};

// Serves until the page's Quit or a signal ends the process. Prints the URL (with its token) on
// stdout first; a port that cannot be bound is a pace::Error naming --port.
void serve_annotation_page(const AnnotateServeOptions& options);

}  // namespace pace::cli
