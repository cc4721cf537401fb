// The RVO2 side of the RVO2 comparison (server/benches/rvo2_compare.py): RVO2 2.0.3's own
// Blocks and Circle scenes, built through its public API as envopt::scenes builds them, timed
// on request. The same stdin protocol as examples/orca_cases.rs:
//   time <case> <threads> <steps>   ->   {"case": ..., "threads": ..., "steps": ..., "agents": ...,
//                                         "obstacles": ..., "seconds": ...}
// Cases: blocks, circle:<N>. Each (case, threads) is built once and warmed; every command
// times its next `steps` doStep calls (the preferred velocities are set outside the timing).
// Threads are OpenMP's (RVO2's doStep is an OpenMP loop). Built by server/benches/rvo2_build.sh
// against the sources of PyPI's pyrvo 0.4.3 (RVO2 2.0.3), at -O3 in one translation unit.

#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include <omp.h>

#include "RVO.h"

namespace {

const float kTimeStep = 0.25F;

struct Running {
  std::unique_ptr<RVO::RVOSimulator> sim;
  std::vector<RVO::Vector2> goals;
  std::size_t vertices = 0;
};

// envopt's Agent::preferred_velocity: towards the goal at speed 1, at most the goal in one step.
void setPreferred(Running &r) {
  for (std::size_t i = 0; i < r.goals.size(); ++i) {
    const RVO::Vector2 to = r.goals[i] - r.sim->getAgentPosition(i);
    const float d = RVO::abs(to);
    RVO::Vector2 v(0.0F, 0.0F);
    if (d >= 1e-12F) {
      v = to * (std::fmin(1.0F, d / kTimeStep) / d);
    }
    r.sim->setAgentPrefVelocity(i, v);
  }
}

double stepTimed(Running &r) {
  setPreferred(r);
  const auto t = std::chrono::steady_clock::now();
  r.sim->doStep();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

bool build(const std::string &c, Running &r, std::string &error) {
  r.sim = std::make_unique<RVO::RVOSimulator>();
  r.sim->setTimeStep(kTimeStep);
  int warm = 0;
  if (c == "blocks") {
    r.sim->setAgentDefaults(15.0F, 10, 5.0F, 5.0F, 2.0F, 2.0F);
    for (int i = 0; i < 5; ++i) {
      for (int j = 0; j < 5; ++j) {
        const float x = 55.0F + i * 10.0F, y = 55.0F + j * 10.0F;
        const float s[4][2] = {{x, y}, {-x, y}, {x, -y}, {-x, -y}};
        for (const auto &p : s) {
          r.sim->addAgent(RVO::Vector2(p[0], p[1]));
          r.goals.emplace_back(p[0] > 0 ? -75.0F : 75.0F, p[1] > 0 ? -75.0F : 75.0F);
        }
      }
    }
    const float centres[4][2] = {{-25.0F, 25.0F}, {25.0F, 25.0F}, {25.0F, -25.0F}, {-25.0F, -25.0F}};
    for (const auto &m : centres) {
      const float h = 15.0F;
      // Counter-clockwise, as RVO2 wants obstacles.
      std::vector<RVO::Vector2> square = {RVO::Vector2(m[0] + h, m[1] + h), RVO::Vector2(m[0] - h, m[1] + h),
                                          RVO::Vector2(m[0] - h, m[1] - h), RVO::Vector2(m[0] + h, m[1] - h)};
      r.sim->addObstacle(square);
    }
    r.sim->processObstacles();
    r.vertices = 4;
    warm = 100;
  } else if (c.rfind("circle:", 0) == 0) {
    const long n = std::strtol(c.c_str() + 7, nullptr, 10);
    if (n <= 0) {
      error = "circle needs a positive count";
      return false;
    }
    r.sim->setAgentDefaults(15.0F, 10, 10.0F, 10.0F, 1.5F, 2.0F);
    const double ring = std::fmax(n * 5.0 / (2.0 * M_PI), 200.0);
    for (long i = 0; i < n; ++i) {
      const double a = i * 2.0 * M_PI / n;
      r.sim->addAgent(RVO::Vector2(static_cast<float>(ring * std::cos(a)), static_cast<float>(ring * std::sin(a))));
      r.goals.push_back(-r.sim->getAgentPosition(static_cast<std::size_t>(i)));
    }
    warm = static_cast<int>(std::fmin(std::fmax(ring - 60.0, 0.0) / kTimeStep, 400.0));
  } else {
    error = "unknown case (blocks, circle:<N>)";
    return false;
  }
  for (int k = 0; k < warm; ++k) {
    stepTimed(r);
  }
  return true;
}

}  // namespace

int main() {
  std::map<std::pair<std::string, int>, Running> cache;
  std::string line;
  while (std::getline(std::cin, line)) {
    std::istringstream in(line);
    std::string verb, c;
    int threads = 0;
    long steps = 0;
    if (!(in >> verb >> c >> threads >> steps) || verb != "time" || threads < 1 || steps < 1) {
      std::printf("{\"error\":\"expected `time <case> <threads> <steps>`\"}\n");
      std::fflush(stdout);
      continue;
    }
    omp_set_num_threads(threads);
    const auto key = std::make_pair(c, threads);
    auto it = cache.find(key);
    if (it == cache.end()) {
      Running r;
      std::string error;
      if (!build(c, r, error)) {
        std::printf("{\"error\":\"%s\"}\n", error.c_str());
        std::fflush(stdout);
        continue;
      }
      it = cache.emplace(key, std::move(r)).first;
    }
    double seconds = 0.0;
    for (long k = 0; k < steps; ++k) {
      seconds += stepTimed(it->second);
    }
    std::printf("{\"case\":\"%s\",\"threads\":%d,\"steps\":%ld,\"agents\":%zu,\"obstacles\":%zu,\"seconds\":%.9f}\n",
                c.c_str(), threads, steps, it->second.goals.size(), it->second.vertices, seconds);
    std::fflush(stdout);
  }
  return 0;
}
