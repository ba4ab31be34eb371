#include "sim/tasks/tasks.h"

#include <sstream>

#include "core/error.h"
#include "sim/tasks/basket_red_blue/basket_red_blue.h"
#include "sim/tasks/plates_left_right/plates_left_right.h"
#include "sim/tasks/drawer_open_place/drawer_open_place.h"
#include "sim/tasks/stove_pot/stove_pot.h"
#include "sim/tasks/stack_three/stack_three.h"
#include "sim/tasks/basket_and_plate/basket_and_plate.h"
#include "sim/tasks/drawer_place_close/drawer_place_close.h"
#include "sim/tasks/drawer_open_place_close/drawer_open_place_close.h"
#include "sim/tasks/basket_then_stove/basket_then_stove.h"
#include "sim/tasks/stove_pot_plate/stove_pot_plate.h"

namespace pace::sim {

std::vector<std::shared_ptr<const Task>> make_tasks() {
  return {
      std::make_shared<BasketRedBlue>(),
      std::make_shared<PlatesLeftRight>(),
      std::make_shared<DrawerOpenPlace>(),
      std::make_shared<StovePot>(),
      std::make_shared<StackThree>(),
      std::make_shared<BasketAndPlate>(),
      std::make_shared<DrawerPlaceClose>(),
      std::make_shared<DrawerOpenPlaceClose>(),
      std::make_shared<BasketThenStove>(),
      std::make_shared<StovePotPlate>(),
  };
}

int64_t task_count() { return static_cast<int64_t>(make_tasks().size()); }

std::shared_ptr<const Task> make_task(int64_t id) {
  auto tasks = make_tasks();
  if (id < 0 || id >= static_cast<int64_t>(tasks.size())) {
    throw Error("unknown task id " + std::to_string(id) + " (valid: 0.." + std::to_string(tasks.size() - 1) +
                ", see `pace sim list`)");
  }
  return tasks[static_cast<size_t>(id)];
}

std::vector<int64_t> parse_task_list(const std::string& spec) {
  const auto tasks = make_tasks();
  std::vector<int64_t> ids;
  if (spec == "all") {
    for (size_t i = 0; i < tasks.size(); ++i) ids.push_back(static_cast<int64_t>(i));
    return ids;
  }
  std::stringstream in(spec);
  std::string item;
  while (std::getline(in, item, ',')) {
    if (item.empty()) throw Error("empty entry in task list '" + spec + "'");
    int64_t id = -1;
    for (size_t i = 0; i < tasks.size(); ++i) {
      if (tasks[i]->name() == item) id = static_cast<int64_t>(i);
    }
    if (id < 0) {
      size_t used = 0;
      try {
        id = std::stoll(item, &used);
      } catch (const std::exception&) {
        used = 0;
      }
      if (used != item.size()) throw Error("unknown task '" + item + "' (give ids or names, see `pace sim list`)");
      make_task(id);  // range check
    }
    ids.push_back(id);
  }
  if (ids.empty()) throw Error("no task given");
  return ids;
}

}  // namespace pace::sim
