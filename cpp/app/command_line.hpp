// The command line: one parser (CLI11) with a subcommand per command, each with its
// own options, help and checks. Every option is declared once, with its description
// and its check; the usage lines and the help are made from those declarations.
#pragma once

#include "exit_codes.hpp"

#include <grainca/parallel.hpp>

#include <CLI/CLI.hpp>

#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <iostream>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

namespace grainca::app {

// What a command was given.
struct Options {
    std::string command;
    std::string file;    // the command's one file: SCENE.toml, OUT.h5 or SWEEP.toml
    std::string output;  // -o: run's OUT.h5, sweep's DIR
    int threads = 0;     // 0: all
    bool progress = false, quiet = false, force = false;
    bool json_progress = false;  // --progress-format json
    std::optional<double> end;
    double checkpoint_seconds = 600;
    bool plan = false, index_only = false;

    // --quiet wins; json is for a program reading the pipe, so it needs no terminal.
    bool show_progress() const { return !quiet && (progress || json_progress || ::isatty(2)); }
};

inline double finite_number(const std::string& option, const std::string& v) {
    errno = 0;
    char* endp = nullptr;
    const double x = std::strtod(v.c_str(), &endp);
    if (v.empty() || *endp != '\0' || errno == ERANGE || !std::isfinite(x))
        throw Usage(option + " needs a finite number (got \"" + v + "\")");
    return x;
}

// Greedy word wrap of `text` to `width` columns, every line after the first indented by `indent`.
inline std::string wrap(const std::string& text, std::size_t indent, std::size_t width = 88) {
    std::istringstream words(text);
    std::string out, line, w;
    while (words >> w) {
        if (!line.empty() && indent + line.size() + 1 + w.size() > width) {
            out += line + "\n" + std::string(indent, ' ');
            line.clear();
        }
        line += (line.empty() ? "" : " ") + w;
    }
    return out + line;
}

class CommandLine {
  public:
    CommandLine() : app_("Runs a grainca scene (TOML, schema v1) and writes an HDF5 file (docs/output.md).", "grainca") {
        app_.formatter(std::make_shared<Formatter>(*this));
        app_.set_help_flag("-h,--help", "this text (after a command: that command's help)");
        app_.add_flag_callback("-V,--version", [] { throw Version(); }, "the version");
        // A first word that is no command (the commands are matched before it).
        app_.add_option_function<std::string>("COMMAND", [](const std::string& c) {
            if (c == "help") throw CLI::CallForHelp();
            throw Usage("unknown command \"" + c + "\" (see grainca --help)");
        });
        // A scene file named like a command is the scene, not a second command.
        app_.require_subcommand(0, 1);
        app_.allow_extras();  // an option before the command: parse() says where it goes
        app_.footer(checkpoints_help + "\n" + exit_codes_help(true));
        define_commands();
    }
    CommandLine(const CommandLine&) = delete;
    CommandLine& operator=(const CommandLine&) = delete;

    // -V, --version: main prints the version (it knows the libraries).
    struct Version {};

    // Parses argv. Returns the exit code when there is nothing to run (the help was
    // printed); throws Usage (exit 2) for a bad command line and Version for -V.
    std::optional<int> parse(int argc, char** argv) {
        try {
            app_.parse(argc, argv);
        } catch (const CLI::CallForHelp&) {
            const auto chosen = app_.get_subcommands();
            std::cout << help(chosen.empty() ? app_ : *chosen.front());
            return exit_done;
        } catch (const CLI::ParseError& e) {
            const auto chosen = app_.get_subcommands();
            throw Usage(std::string(e.what()) + see(chosen.empty() ? nullptr : chosen.front()));
        }
        const auto chosen = app_.get_subcommands();
        if (chosen.empty()) throw Usage("no command (see grainca --help)");
        const CLI::App& c = *chosen.front();
        o_.command = c.get_name();
        for (const std::string& w : app_.remaining()) {  // an option before the command
            const std::string name = w.substr(0, w.find('='));
            if (c.get_option_no_throw(name))
                throw Usage(name + " goes after the command: grainca " + c.get_name() + " ... " + name + see(&c));
            throw Usage("unknown option " + name + see(&c));
        }
        check(c);
        return std::nullopt;
    }

    const Options& options() const { return o_; }

    // "grainca run SCENE.toml -o OUT.h5 [--threads N] ...", from the command's options.
    std::string usage(const CLI::App& c) const {
        std::string u = "grainca " + c.get_name();
        std::vector<const CLI::Option*> shown;
        for (const CLI::Option* o : c.get_options()) {
            if (o == c.get_help_ptr() || std::find(shown.begin(), shown.end(), o) != shown.end()) continue;
            if (o->get_positional()) {
                u += " " + o->get_name();
                continue;
            }
            if (needed(c, o)) {
                u += " " + call(o, true);
                continue;
            }
            std::string alt = call(o, false);
            for (const CLI::Option* x : o->get_excludes()) {
                alt += " | " + call(x, false);
                shown.push_back(x);
            }
            u += " [" + alt + "]";
        }
        return u;
    }

    std::string help(const CLI::App& c) const {
        std::ostringstream os;
        const bool top = c.get_parent() == nullptr;
        os << "usage:\n";
        if (top) {
            for (const CLI::App* s : commands()) os << "  " << usage(*s) << "\n";
            os << "  grainca COMMAND --help | grainca --help | --version\n\n" << wrap(c.get_description(), 0) << "\n\ncommands:\n";
            for (const CLI::App* s : commands()) os << paragraph(*s);
        } else {
            os << "  " << usage(c) << "\n\n" << paragraph(c);
        }
        os << "\noptions:\n";
        std::vector<const CLI::Option*> rows;
        for (const CLI::Option* o : c.get_options())
            if (!o->get_positional() && o != c.get_help_ptr()) rows.push_back(o);
        if (c.get_help_ptr()) rows.push_back(c.get_help_ptr());  // last: it is in every command
        for (const CLI::Option* o : rows) {
            std::string name = names(o);
            if (name.size() < 27) name.resize(27, ' ');
            else name += "\n" + std::string(29, ' ');
            os << "  " << name << wrap(o->get_description(), 29) << "\n";
        }
        if (top) os << "\nEach command's own options and help: grainca COMMAND --help.\n";
        if (!c.get_footer().empty()) os << "\n" << c.get_footer();
        return os.str();
    }

  private:
    inline static const std::string checkpoints_help =
        "checkpoints are written every [output] checkpoint_every of model time, every\n"
        "--checkpoint-interval seconds, and on SIGINT or SIGTERM.\n";

    struct Formatter : CLI::Formatter {
        explicit Formatter(const CommandLine& cl) : cl_(cl) {}
        std::string make_help(const CLI::App* app, std::string, CLI::AppFormatMode) const override { return cl_.help(*app); }
        const CommandLine& cl_;
    };

    // An argument without which a command cannot start: `what` names it in the error.
    struct Need {
        const CLI::App* command;
        const CLI::Option* option;
        std::string what;
    };

    CLI::App& command(const std::string& name, const std::string& description, bool runs) {
        CLI::App& c = *app_.add_subcommand(name, description);
        c.set_help_flag("-h,--help", "this help");
        c.allow_extras();  // reported by check(), which knows the other commands' options
        if (runs) c.footer(checkpoints_help + "\n" + exit_codes_help(name == "sweep"));
        return c;
    }

    void file(CLI::App& c, const std::string& name, const std::string& what) {
        needs_.push_back({&c, c.add_option(name, o_.file), what});
    }

    void output(CLI::App& c, const std::string& type, const std::string& description, const std::string& what) {
        needs_.push_back({&c, c.add_option("-o,--output", o_.output, description)->type_name(type), what});
    }

    void threads(CLI::App& c) {
        c.add_option_function<std::string>("-t,--threads", [this](const std::string& x) {
             char* endp = nullptr;
             errno = 0;
             const long n = std::strtol(x.c_str(), &endp, 10);
             if (x.empty() || *endp != '\0' || errno == ERANGE || n < 1 || n > 4096)
                 throw Usage("--threads needs a whole number from 1 to 4096 (got \"" + x + "\")");
             o_.threads = static_cast<int>(n);
         }, "OpenMP threads, exactly N (a lattice of fewer than " +
                std::to_string(static_cast<long long>(parallel_min_cells)) +
                " cells runs on one). Default: all the CPUs this process may use while that is measured to be "
                "faster, and one while other programs hold the cores (the run measures both as it goes; "
                "docs/performance.md). Results do not depend on it")->type_name("N");
    }

    void progress(CLI::App& c, bool formats) {
        c.add_flag("-p,--progress", o_.progress, "a progress line on stderr (default: only on a terminal)");
        c.add_flag("-q,--quiet", o_.quiet, "no progress line, even on a terminal");
        if (!formats) return;
        c.add_option_function<std::string>("--progress-format", [this](const std::string& f) {
             if (f != "line" && f != "json") throw Usage("--progress-format is line or json (got \"" + f + "\")");
             o_.json_progress = f == "json";
         }, "line (default): one updating line for people; json: one JSON object per line on stderr, "
            "for programs (implies --progress)")->type_name("FMT");
    }

    void checkpoint_interval(CLI::App& c) {
        c.add_option_function<std::string>("--checkpoint-interval", [this](const std::string& v) {
             o_.checkpoint_seconds = finite_number("--checkpoint-interval", v);
             if (o_.checkpoint_seconds < 0) throw Usage("--checkpoint-interval must be >= 0 seconds");
         }, "also checkpoint every SECONDS of wall time (default 600; 0: never)")->type_name("SECONDS");
    }

    void define_commands() {
        CLI::App& run = command("run", "run SCENE.toml to its end and write OUT.h5. While it runs, its state is in the "
                                "directory OUT.h5.run/ (checkpoints, snapshots); OUT.h5 appears, complete, only when "
                                "the run ends.", true);
        file(run, "SCENE.toml", "one scene file");
        output(run, "OUT.h5", "the output file", "an output file");
        threads(run);
        progress(run, true);
        run.add_flag("-f,--force", o_.force, "replace OUT.h5 and discard an unfinished OUT.h5.run/");
        checkpoint_interval(run);

        CLI::App& resume = command("resume", "continue the run of OUT.h5 from its last checkpoint (OUT.h5.run/), or "
                                   "a finished OUT.h5 to a later --end. The result is bit-identical to a run that "
                                   "was never interrupted.", true);
        file(resume, "OUT.h5", "one output file");
        resume.add_option_function<std::string>("--end", [this](const std::string& v) {
            o_.end = finite_number("--end", v);
        }, "run to model time T instead of the scene's time.end")->type_name("T");
        threads(resume);
        progress(resume, true);
        checkpoint_interval(resume);

        CLI::App& info = command("info", "print the scene, the progress and what the file (or run) holds.", false);
        file(info, "OUT.h5", "one file");

        CLI::App& check = command("check", "validate SCENE.toml as `run` would and print its canonical form.", false);
        file(check, "SCENE.toml", "one scene file");

        CLI::App& sweep = command("sweep", "run the members of a sweep of scenes (docs/sweeps.md) that are not "
                                  "complete, one after the other, each as run (or resume) would, to DIR/<name>.h5; "
                                  "then write DIR/index.h5 over all of them. A member that fails is reported and "
                                  "the others run.", true);
        file(sweep, "SWEEP.toml", "one sweep file");
        output(sweep, "DIR", "the output directory", "an output directory");
        threads(sweep);
        progress(sweep, false);  // a sweep's own line per member; programs read its index
        checkpoint_interval(sweep);
        CLI::Option* plan = sweep.add_flag("--plan", o_.plan, "write the member scenes, print one JSON line per "
                                           "member, run nothing");
        CLI::Option* index_only = sweep.add_flag("--index-only", o_.index_only, "only rewrite DIR/index.h5 from "
                                                 "what DIR holds");
        plan->excludes(index_only);
    }

    // What CLI11 leaves to the command: its needed arguments, and words it did not
    // take (an option of another command, a second file).
    void check(const CLI::App& c) const {
        for (const std::string& w : c.remaining()) {
            if (w == "--") continue;  // CLI11 keeps it; what follows it are files
            const std::string name = w.substr(0, w.find('='));
            if (name.size() < 2 || name[0] != '-' || std::isdigit(static_cast<unsigned char>(name[1])) || name[1] == '.' ||
                c.get_option_no_throw(name))  // an option's name after "--" is a file's
                throw Usage(c.get_name() + " takes " + what_file(c) + ", not also \"" + w + "\"" + see(&c));
            std::vector<std::string> owners;
            for (const CLI::App* s : commands())
                if (s != &c && s->get_option_no_throw(name)) owners.push_back(s->get_name());
            std::string list;
            for (std::size_t k = 0; k < owners.size(); ++k)
                list += (k == 0 ? "" : k + 1 == owners.size() ? " and " : ", ") + owners[k];
            if (!owners.empty()) throw Usage(name + " is for " + list + ", not " + c.get_name() + see(&c));
            throw Usage("unknown option " + name + see(&c));
        }
        for (const Need& n : needs_)
            if (n.command == &c && n.option->count() == 0)
                throw Usage(c.get_name() + " needs " + n.what + ": " +
                            (n.option->get_positional() ? usage(c) : call(n.option, true)));
    }

    std::string what_file(const CLI::App& c) const {
        for (const Need& n : needs_)
            if (n.command == &c && n.option->get_positional()) return n.what;
        return "no file";
    }

    bool needed(const CLI::App& c, const CLI::Option* o) const {
        return std::any_of(needs_.begin(), needs_.end(), [&](const Need& n) { return n.command == &c && n.option == o; });
    }

    std::vector<const CLI::App*> commands() const {
        return app_.get_subcommands([](const CLI::App*) { return true; });
    }

    static std::string see(const CLI::App* c) {
        return " (see grainca " + (c && c->get_parent() ? c->get_name() + " " : std::string()) + "--help)";
    }

    // "-o OUT.h5" (short) or "--threads N" (long), as a usage line calls it.
    static std::string call(const CLI::Option* o, bool short_name) {
        const auto& s = o->get_snames();
        const auto& l = o->get_lnames();
        std::string n = short_name && !s.empty() ? "-" + s.front() : l.empty() ? "-" + s.front() : "--" + l.front();
        return o->get_type_name().empty() ? n : n + " " + o->get_type_name();
    }

    // "-o, --output OUT.h5", as the options list shows it.
    static std::string names(const CLI::Option* o) {
        std::string n;
        for (const auto& s : o->get_snames()) n += (n.empty() ? "-" : ", -") + s;
        for (const auto& l : o->get_lnames()) n += (n.empty() ? "--" : ", --") + l;
        return o->get_type_name().empty() ? n : n + " " + o->get_type_name();
    }

    // "  run      run SCENE.toml to its end ...", wrapped under itself.
    static std::string paragraph(const CLI::App& c) {
        std::string head = "  " + c.get_name();
        head.resize(std::max<std::size_t>(head.size() + 1, 11), ' ');
        return head + wrap(c.get_description(), 11) + "\n";
    }

    CLI::App app_;
    Options o_;
    std::vector<Need> needs_;
};

}  // namespace grainca::app
