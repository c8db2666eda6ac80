#include "xdmf.hpp"

#include <locale>
#include <sstream>

namespace firn::xdmf {
namespace {

std::ostringstream classic_stream() {
  std::ostringstream s;
  s.imbue(std::locale::classic());
  s.precision(17);
  return s;
}

void write_data_item(std::ostream& x, const DataItem& item) {
  x << "          <DataItem ";
  if (!item.name.empty()) x << "Name=\"" << item.name << "\" ";
  x << "Dimensions=\"" << item.dimensions << "\" NumberType=\"" << item.number_type
    << "\" Precision=\"" << item.precision << "\" Format=\"" << item.format << "\">" << item.text
    << "</DataItem>\n";
}

}  // namespace

std::string number(double value) {
  std::ostringstream s = classic_stream();
  s << value;
  return s.str();
}

std::string temporal_collection(const std::string& name, const std::vector<UniformGrid>& grids) {
  std::ostringstream x = classic_stream();
  x << "<?xml version=\"1.0\" ?>\n"
    << "<!DOCTYPE Xdmf SYSTEM \"Xdmf.dtd\" []>\n"
    << "<Xdmf Version=\"2.0\">\n"
    << "  <Domain>\n"
    << "    <Grid Name=\"" << name << "\" GridType=\"Collection\" CollectionType=\"Temporal\">\n";
  for (const UniformGrid& g : grids) {
    x << "      <Grid Name=\"" << g.name << "\" GridType=\"Uniform\">\n"
      << "        <Time Value=\"" << number(g.time) << "\"/>\n"
      << "        <Topology TopologyType=\"" << g.topology_type << "\"";
    for (const auto& [key, value] : g.topology_attributes) x << ' ' << key << "=\"" << value << "\"";
    if (g.topology_data.empty()) {
      x << "/>\n";
    } else {
      x << ">\n";
      for (const DataItem& item : g.topology_data) write_data_item(x, item);
      x << "        </Topology>\n";
    }
    x << "        <Geometry GeometryType=\"" << g.geometry_type << "\">\n";
    for (const DataItem& item : g.geometry_data) write_data_item(x, item);
    x << "        </Geometry>\n";
    for (const Attribute& a : g.attributes) {
      x << "        <Attribute Name=\"" << a.name << "\" AttributeType=\"" << a.type
        << "\" Center=\"Node\">\n";
      write_data_item(x, a.data);
      x << "        </Attribute>\n";
    }
    x << "      </Grid>\n";
  }
  x << "    </Grid>\n"
    << "  </Domain>\n"
    << "</Xdmf>\n";
  return x.str();
}

}  // namespace firn::xdmf
