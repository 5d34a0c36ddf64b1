// The progress of a run on stderr, in one of two forms from the same moments:
//   line (for people): one updating line, step, model time, sub-steps, cell-updates
//        per second and ETA;
//   json (for programs): one JSON object per line, what every Python front end draws
//        its own progress from (grainca.runs, so grainca.run and python -m grainca):
//   {"step": 120, "end_step": 1000, "time": 0.06, "cycles_done": 0, "cycles": null, "cells": 1000,
//    "segregation_substeps": 240}   (cumulative, docs/model.md "Sub-steps")
// end_step is null with [cycles]; cycles (the scene's count) is null without.
// In json form the run's events are records too, the moments a watching program (or a
// test) waits for instead of a clock:
//   {"event": "checkpoint", "step": 400, "time": 0.2}   a checkpoint is in place
//   {"event": "snapshot", ...}, {"event": "hold", ...}   (GRAINCA_HOLD_AT_STEP, docs/output.md)
#pragma once

#include <grainca/grainca.hpp>
#include <grainca/io/series.hpp>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <iostream>
#include <sstream>
#include <string>

namespace grainca::app {

class ProgressLine {
  public:
    ProgressLine(bool on, std::int64_t end_step, bool cycles, bool json = false)
        : on_(on), end_(end_step), cycles_(cycles), json_(json) {}
    template <class S>
    void operator()(const S& sim, bool last = false) {
        if (!on_) return;
        const auto now = Clock::now();
        if (!started_) {
            started_ = true;
            t0_ = now;
            s0_ = sim.steps();
            sub0_ = sim.counters()["segregation_substeps"];
        }
        if (!last && now < next_) return;
        next_ = now + std::chrono::milliseconds(500);
        const double el = std::chrono::duration<double>(now - t0_).count();
        const double steps = static_cast<double>(sim.steps() - s0_);
        // A channel's cells are every station's.
        const double cells = static_cast<double>(grainca::io::record_rows(sim.scene())) * static_cast<double>(sim.scene().lattice.nx);
        if (json_) {
            std::ostringstream js;
            js.precision(17);
            js << "{\"step\": " << sim.steps() << ", \"end_step\": ";
            if (!cycles_ && end_ < INT64_MAX) js << end_;
            else js << "null";
            js << ", \"time\": " << sim.time() << ", \"cycles_done\": " << sim.cycles_done() << ", \"cycles\": ";
            if (cycles_) js << sim.scene().cycles->count;
            else js << "null";
            js << ", \"cells\": " << static_cast<long long>(cells)
               << ", \"segregation_substeps\": " << sim.counters()["segregation_substeps"] << "}\n";
            std::cerr << js.str() << std::flush;
            return;
        }
        std::ostringstream os;
        os << "\rgrainca: step " << sim.steps();
        if (!cycles_ && end_ < INT64_MAX) os << "/" << end_;
        os << "  t " << grainca::show_number(sim.time());
        if (cycles_) os << "  cycle " << sim.cycles_done() << "/" << sim.scene().cycles->count;
        if (steps > 0 && sim.scene().template on<grainca::Segregation>()) {
            // Segregation sub-steps per step since the line started (1: no step was split).
            char sub[32];
            std::snprintf(sub, sizeof sub, "%.3g", static_cast<double>(sim.counters()["segregation_substeps"] - sub0_) / steps);
            os << "  seg sub-steps " << sub << "/step";
        }
        if (el > 0 && steps > 0) {
            char rate[32];
            std::snprintf(rate, sizeof rate, "%.3g", steps * cells / el);
            os << "  " << rate << " cell-updates/s";
            if (!cycles_ && end_ < INT64_MAX) {
                const double eta = static_cast<double>(end_ - sim.steps()) * el / steps;
                const long e = static_cast<long>(eta + 0.5);
                char buf[32];
                std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", e / 3600, (e / 60) % 60, e % 60);
                os << "  ETA " << buf;
            }
        }
        std::string line = os.str();
        if (line.size() < width_) line += std::string(width_ - line.size(), ' ');
        width_ = std::max(width_, line.size());
        std::cerr << line << std::flush;
        shown_ = true;
    }
    void end() {
        if (shown_) std::cerr << "\n" << std::flush;
        shown_ = false;
    }

    // A run's event, as one JSON record (json form only: the line for people has none).
    template <class S>
    void event(const std::string& name, const S& sim) {
        if (!on_ || !json_) return;
        std::cerr << event_record(name, sim) << std::flush;
    }
    template <class S>
    static std::string event_record(const std::string& name, const S& sim) {
        std::ostringstream js;
        js.precision(17);
        js << "{\"event\": \"" << name << "\", \"step\": " << sim.steps() << ", \"time\": " << sim.time()
           << ", \"cycles_done\": " << sim.cycles_done() << "}\n";
        return js.str();
    }

  private:
    using Clock = std::chrono::steady_clock;
    bool on_;
    std::int64_t end_;
    bool cycles_, json_;
    bool started_ = false, shown_ = false;
    Clock::time_point t0_, next_;
    std::int64_t s0_ = 0;
    std::uint64_t sub0_ = 0;
    std::size_t width_ = 0;
};

}  // namespace grainca::app
