#pragma once
// The registry of the embedded benchmark's tasks: the task id is the index in make_tasks().
// Adding a task: one folder under sim/tasks/<name>/ and one line in tasks.cpp.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "sim/task.h"

namespace pace::sim {

std::vector<std::shared_ptr<const Task>> make_tasks();
int64_t task_count();
// Unknown id: a pace::Error listing the valid range.
std::shared_ptr<const Task> make_task(int64_t id);
// "all", or a comma-separated list of ids and/or task names. Bad entries: pace::Error.
std::vector<int64_t> parse_task_list(const std::string& spec);

}  // namespace pace::sim
