// Reading a scene or sweep file where a signal can stop it. toml11 cannot be stopped
// part-way, and a scene of tens of megabytes takes seconds to read, so the file is
// read on a thread of its own while the command waits for it or for SIGINT/SIGTERM.
// Nothing has been written then, so a signal that arrives meanwhile ends the command
// at once (exit 3, "nothing was written"), leaving the reading thread to the end of
// the process. A signal that came before the reading began stops the command where it
// stopped before (a run at its first step, with a checkpoint).
#pragma once

#include "run_to_end.hpp"

#include <chrono>
#include <future>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>

namespace grainca::app {

// A signal stopped the command before it wrote anything; main ends the process at
// once (std::_Exit: the reading thread may still be running).
struct StoppedEarly : std::runtime_error {
    using std::runtime_error::runtime_error;
};

// f() (which must own what it reads: it may outlive the call), or StoppedEarly.
template <class F>
auto interruptible(const std::string& what, F f) -> decltype(f()) {
    using R = decltype(f());
    const bool signalled_before = g_stop != 0;
    auto task = std::make_shared<std::packaged_task<R()>>(std::move(f));
    std::future<R> done = task->get_future();
    std::thread([task] { (*task)(); }).detach();
    while (done.wait_for(std::chrono::milliseconds(20)) != std::future_status::ready)
        if (g_stop && !signalled_before)
            throw StoppedEarly("interrupted while reading " + what + "; nothing was written (run the command again)");
    return done.get();
}

}  // namespace grainca::app
