// A configuration file of the examples that holds one object under one key
// ({"robocomp": {…}}, {"perception": {…}}), read strictly: anything else in
// it is an error that names the file and the key.
#pragma once

#include <expected>
#include <filesystem>
#include <fstream>
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace duet {

/// The object under `key` in `file` (null when the file has none).
inline std::expected<nlohmann::json, std::string> read_json_section(const std::filesystem::path& file,
                                                                    const std::string& key) {
  std::ifstream in(file);
  if (!in) return std::unexpected(file.string() + ": cannot be read");
  // A key twice in one object is refused (nlohmann keeps the last one silently).
  std::vector<std::set<std::string>> keys;  // per open object
  std::string duplicate;
  const nlohmann::json::parser_callback_t callback = [&](int, nlohmann::json::parse_event_t event, nlohmann::json& parsed) {
    using event_t = nlohmann::json::parse_event_t;
    if (event == event_t::object_start) keys.emplace_back();
    else if (event == event_t::object_end && !keys.empty()) keys.pop_back();
    else if (event == event_t::key && !keys.empty() && !keys.back().insert(parsed.get<std::string>()).second &&
             duplicate.empty())
      duplicate = parsed.get<std::string>();
    return true;
  };
  const nlohmann::json root = nlohmann::json::parse(in, callback, /*allow_exceptions=*/false);
  if (root.is_discarded()) return std::unexpected(file.string() + ": not JSON");
  if (!duplicate.empty()) return std::unexpected(file.string() + ": " + duplicate + ": a key given twice");
  if (!root.is_object()) return std::unexpected(file.string() + ": not a JSON object");
  for (const auto& [k, value] : root.items())
    if (k != key) return std::unexpected(file.string() + ": " + k + ": unknown key (only \"" + key + "\")");
  return root.contains(key) ? root[key] : nlohmann::json();
}

}  // namespace duet
