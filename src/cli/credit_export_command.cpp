// `pace credit export`: a labels file as a per-frame table for the user's own trainer, keyed by
// the source file, the source demo and the frame there. Parsing and printing only; the work is
// credit/credit_export.h.
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "cli/commands.h"
#include "credit/credit_export.h"

namespace pace::cli {

void add_credit_export_command(CLI::App& app) {
  CLI::App* credit = app.get_subcommand("credit");
  auto* cmd = credit->add_subcommand(
      "export",
      "Write credit labels per frame for your own trainer: source_file, source_demo, frame (its index in the\n"
      "source demo), episode, episode_index, index, task_id, success, source, round, condition (0 none,\n"
      "1 positive, 2 negative), credit and the costs. By extension: .csv, .jsonl, .h5 (keyed\n"
      "/<source_file>/<source_demo>/). First every source file is opened and each demo's frame count\n"
      "compared with the store's; a source that changed since the import is refused.\n"
      "Example: pace credit export --data annotated.h5 --labels labels.h5 --out labels.csv --out labels.jsonl");
  struct Args {
    std::string data, labels;
    std::vector<std::string> outs;
    CreditExportOptions options;
    bool no_check = false;
  };
  auto a = std::make_shared<Args>();
  cmd->add_option("--data", a->data, "the episode store that was labelled (.h5)")->required();
  cmd->add_option("--labels", a->labels, "labels file from `pace credit label`")->required();
  cmd->add_option("--out", a->outs, "table to write (.csv, .jsonl or .h5); may be given several times")->required();
  cmd->add_option("--source-dir", a->options.source_dir,
                  "folder holding the imported source files (default: the store's folder)");
  cmd->add_flag("--no-source-check", a->no_check, "skip the frame-count check against the source files");
  cmd->callback([a] {
    a->options.check_sources = !a->no_check;
    CreditExportResult result = export_credit(a->data, a->labels, a->outs, a->options);
    std::string outs;
    for (const auto& out : a->outs) outs += (outs.empty() ? "" : ", ") + out;
    std::printf("exported %lld frames of %lld episodes (%s) to %s\n", static_cast<long long>(result.rows),
                static_cast<long long>(result.episodes),
                a->no_check ? "sources not checked"
                            : (std::to_string(result.sources_checked) + " source files checked: frame counts match")
                                  .c_str(),
                outs.c_str());
  });
}

}  // namespace pace::cli
