// `pace data annotate`: phase boundaries for a user's own episodes, from a CSV / JSON file
// (targets/phase_annotation.h) or marked by hand on a local web page (cli/annotate_server.h).
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>

#include "cli/annotate_server.h"
#include "cli/commands.h"
#include "core/error.h"
#include "targets/phase_annotation.h"

namespace pace::cli {

namespace {

std::string default_boundaries_path(const std::string& store) {
  std::filesystem::path p(store);
  p.replace_extension(".boundaries.csv");
  return p.string();
}

}  // namespace

void add_annotate_command(CLI::App& app) {
  CLI::App* data = app.get_subcommand("data");
  auto* cmd = data->add_subcommand(
      "annotate",
      "Write phase labels (phase, progress, num_phases per task) from hand-marked phase boundaries.\n"
      "A boundaries file (.csv or .json) gives per episode the first frame of each phase, and optionally the\n"
      "progress a failed episode reached in its unfinished last phase:\n"
      "  episode,phase,first_frame,final_progress\n"
      "  demo_0,0,0,\n"
      "  demo_0,1,41,\n"
      "  demo_1,0,0,\n"
      "  demo_1,1,50,0.4\n"
      "--serve opens a page to mark them on the camera frames instead. It is served on this machine only\n"
      "(127.0.0.1) and only to the address it prints, http://127.0.0.1:PORT/?token=...: the token is new on\n"
      "every run, and requests without it (from other web pages, say) are refused.\n"
      "Example: pace data annotate libero10.h5 --boundaries boundaries.csv --out annotated.h5\n"
      "         pace data annotate libero10.h5 --serve --port 8080 --boundaries boundaries.csv");
  struct Args {
    std::string store, boundaries, out;
    bool serve = false;
    int port = 8080;
  };
  auto a = std::make_shared<Args>();
  cmd->add_option("FILE", a->store, "episode store (.h5)")->required();
  cmd->add_option("--boundaries", a->boundaries,
                  "boundaries file (.csv or .json) to apply; with --serve, where the page saves (default "
                  "FILE.boundaries.csv, loaded first when it exists)");
  cmd->add_option("--out", a->out,
                  "annotated store to write; with --serve, where the page's 'write store' goes (default: FILE, "
                  "replaced atomically)");
  cmd->add_flag("--serve", a->serve, "serve the annotation page on 127.0.0.1 (this machine only)");
  cmd->add_option("--port", a->port, "port of the page on 127.0.0.1 (0: any free port)")->capture_default_str();
  cmd->callback([a] {
    if (a->port < 0 || a->port > 65535) throw Error("must be in 0..65535", {"", "", "--port"});
    if (a->serve) {
      AnnotateServeOptions options;
      options.store = a->store;
      options.boundaries = a->boundaries.empty() ? default_boundaries_path(a->store) : a->boundaries;
      options.out = a->out.empty() ? a->store : a->out;
      options.port = a->port;
      serve_annotation_page(options);
      return;
    }
    if (a->boundaries.empty()) throw Error("needs --boundaries FILE (or --serve)", {"", "", "--boundaries"});
    if (a->out.empty()) throw Error("needs --out FILE", {"", "", "--out"});
    PhaseAnnotations annotations = read_phase_annotations(a->boundaries);
    AnnotateResult result = annotate_store(a->store, annotations, a->boundaries, a->out);
    std::string tasks;
    for (const auto& [task, phases] : result.task_phases) {
      tasks +=
          (tasks.empty() ? "" : ", ") + ("task " + std::to_string(task)) + ": " + std::to_string(phases) + " phases";
    }
    std::printf("annotated %lld of %lld episodes (%s) into %s\n", static_cast<long long>(result.episodes_annotated),
                static_cast<long long>(result.episodes_total), tasks.c_str(), a->out.c_str());
  });
}

}  // namespace pace::cli
